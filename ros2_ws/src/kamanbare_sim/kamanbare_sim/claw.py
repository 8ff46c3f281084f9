"""Claw grip logic (ROS-free): when a closing claw grips, slips or lets go.

A claw is FREE, GRIPPING or SLIPPED:

* FREE -> GRIPPING when the claw is being closed (duty < 0), has closed to ``grip_angle`` or less
  (but is not yet shut, above ``closed_angle``) and the foot is within ``reach`` of a grippable
  surface (bark: the wall, the trunk). The sim then pins the foot to the surface with a point
  constraint whose force is limited to ``hold_force``, and the bark in the claw stops it at that
  angle: the claw's micro switch stays open.
* GRIPPING -> FREE when the claw is driven open (duty > 0): opening releases.
* GRIPPING -> SLIPPED when the foot has been pulled more than ``slip_distance`` away from its
  anchor (a pull above the constraint's force limit): it lets go. The claw then closes on
  nothing, fully, and trips its micro switch.
* SLIPPED -> FREE once the claw has been opened past ``rearm_angle``.

Closing on nothing (no surface in reach) closes fully: the lower micro switch trips, which is how
the controllers detect an absent support point.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum


class GripState(enum.IntEnum):
    FREE = 0
    GRIPPING = 1
    SLIPPED = 2


@dataclass(frozen=True)
class ClawParams:
    grip_angle: float = 0.30      # rad: the claw grips bark once closed this far
    reach: float = 0.015          # m: foot to bark distance within which the claw can grip
    hold_force: float = 15.0      # N: the most the grip holds (the robot weighs 25.7 N)
    slip_distance: float = 0.008  # m: pulled this far from its anchor, the grip is lost
    rearm_angle: float = 0.50     # rad: after a slip, the claw must open this far to grip again
    closed_angle: float = 0.02    # rad: at or below it the claw is shut, with nothing left to grip


class ClawGrip:
    def __init__(self, params: ClawParams = ClawParams()):
        if not 0 <= params.closed_angle < params.grip_angle < params.rearm_angle:
            raise ValueError('claw: need 0 <= closed_angle < grip_angle < rearm_angle')
        self.p = params
        self.state = GripState.FREE
        self.slips = 0

    def update(self, angle: float, duty: float, surface_distance: float | None = None,
               anchor_separation: float = 0.0) -> str | None:
        """Advance the logic; returns 'grip', 'release', 'slip' or None (nothing happened)."""
        p = self.p
        if self.state == GripState.GRIPPING:
            if duty > 0:
                self.state = GripState.FREE
                return 'release'
            if anchor_separation > p.slip_distance:
                self.state = GripState.SLIPPED
                self.slips += 1
                return 'slip'
            return None
        if self.state == GripState.SLIPPED:
            if angle >= p.rearm_angle:
                self.state = GripState.FREE
            return None
        if self.wants_surface(angle, duty) and surface_distance is not None and surface_distance <= p.reach:
            self.state = GripState.GRIPPING
            return 'grip'
        return None

    def wants_surface(self, angle: float, duty: float) -> bool:
        """True when a surface distance would decide a grip (saves the caller a distance query)."""
        return self.state == GripState.FREE and duty < 0 and self.p.closed_angle < angle <= self.p.grip_angle
