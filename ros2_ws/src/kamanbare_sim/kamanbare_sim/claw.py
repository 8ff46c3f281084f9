"""Claw grip logic (ROS-free): when a closing claw grips, slips or lets go, and how much it holds.

A claw is FREE, GRIPPING or SLIPPED:

* FREE -> GRIPPING when the claw is driven closed (its motor's drive torque after gearbox friction
  below ``-close_drive``: a claw held at its open reference that is pushed a little past it gets a
  small closing torque from its position loop, which does not make it close), is not yet
  (nearly) shut (above ``closed_angle``, 0.1 rad: below it the tip slides along the surface
  rather than digging in) and its finger tip touches grippable bark: the
  tip's collision sphere within ``reach`` (a contact tolerance, 0.5 mm) of the wall or trunk, on a
  patch that is not missing. The sim then pins the tip where it touches (a point constraint, no
  air gap) and the bark in the claw stops it at that angle: the claw's micro switch stays open.
* GRIPPING -> FREE when the claw is driven open: opening releases.
* GRIPPING -> SLIPPED when the grip's force leaves its limit surface (``overloaded``) or the tip
  has been dragged more than ``slip_distance`` from its anchor: it lets go. The claw then closes
  on nothing, fully, and trips its micro switch.
* SLIPPED -> FREE once the claw has been opened past ``rearm_angle``.

Closing on nothing, on the ground or on a missing bark patch closes fully: the tip slides across
the surface without catching, the lower micro switch trips, which is how the controllers detect
an absent support point.

Force limit (``overloaded``): the grip's force on the foot is split into the shear part (tangential
to the bark) and the pull-off part (along the outward surface normal, pulling the foot off the
bark; a push into the bark is carried by the bark and never loosens the claw). The grip holds while

    (shear / shear_force)^2 + (max(pull, 0) / pull_force)^2 <= 1

an ellipse in the (shear, pull-off) plane: the limit applies to the force vector as a whole (no
per-axis allowance), pure shear holds up to ``shear_force``, a pure pull up to ``pull_force``. The
sim measures the force after every physics step, smoothed over ``load_filter`` (single-step solver
impulses move no hook in bark).

Default values and why (the robot: 2.62 kg, weight 25.7 N; the package README, "Grip", has the
measurements): on a vertical wall three claws carry the whole weight in shear, 8.6 N each if shared
evenly; the centre of mass stands about 0.11 m off the bark and the front and rear feet are 0.22 m
apart, so the weight's moment (2.8 N m) pulls the upper claws off the bark with about 13 N, all on
one claw while the other upper leg swings. With the legs held by the motor boards the measured
peaks while one claw lets go and its foot lifts reach 0.68 of the ellipse at 60 N shear / 40 N
pull-off: a margin of about 1.5. Real claws and spines on bark (estimates, not measurements of this
robot): a hooked claw holds mainly in shear, dragged along the surface until an asperity catches it,
and pulled straight out holds a fraction of that, hence the lower pull-off limit; claw and spine
climbers of 2 to 4 kg (RiSE) load each stance foot with some 5 to 15 N, and a mm-deep claw in firm
bark is expected to hold a few tens of newtons in shear before the bark gives way. The claw motor
presses the tip with up to about 50 N (0.59 N m at 12.5 mm), so the finger is not the weak part.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import math


class GripState(enum.IntEnum):
    FREE = 0
    GRIPPING = 1
    SLIPPED = 2


@dataclass(frozen=True)
class ClawParams:
    reach: float = 0.0005         # m: contact tolerance, finger tip to bark, for a grip (no air gap)
    shear_force: float = 60.0     # N: most force along the bark a grip holds
    pull_force: float = 40.0      # N: most force pulling the foot off the bark a grip holds
    slip_distance: float = 0.008  # m: dragged this far from its anchor, the grip is lost
    load_filter: float = 0.01     # s: time constant of the first-order filter on the measured grip force
    rearm_angle: float = 0.50     # rad: after a slip, the claw must open this far to grip again
    # rad: at or below it the claw is (nearly) shut: its tip, pointing almost straight down, only slides
    # along the surface (it moves at 0.2 + q rad to the bark) and digs into nothing, so no grip
    closed_angle: float = 0.1
    # N m (the motor's drive torque after gearbox friction): a claw closes only when driven closed by
    # more than this. A closing claw meets the bark driven at about 0.6 N m (16 grips of a wall climb:
    # 0.61-0.64); a claw pushed past its open reference by the bark it rests on gets 0.03-0.08 N m
    # from its position loop, and must not grip
    close_drive: float = 0.15
    # compatible alias of the former single limit: when > 0 it sets shear_force to this value and
    # pull_force to this value times the default pull/shear ratio (2/3), each only where that limit is
    # left at its default (an explicit shear_force or pull_force wins)
    hold_force: float = 0.0

    def __post_init__(self):
        if self.hold_force > 0.0:
            if self.shear_force == DEFAULT_SHEAR:
                object.__setattr__(self, 'shear_force', float(self.hold_force))
            if self.pull_force == DEFAULT_PULL:
                object.__setattr__(self, 'pull_force', float(self.hold_force) * PULL_SHEAR_RATIO)

    def validate(self) -> None:
        for name in ('shear_force', 'pull_force'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f'claw: {name} must be a finite force > 0 N, got {v}')
        if not 0.0 <= self.reach <= 0.005:
            raise ValueError(f'claw: reach (contact tolerance) {self.reach} m outside 0..0.005')
        if not (math.isfinite(self.close_drive) and self.close_drive >= 0.0):
            raise ValueError(f'claw: close_drive must be a finite torque >= 0, got {self.close_drive}')
        if not 0 <= self.closed_angle < self.rearm_angle:
            raise ValueError('claw: need 0 <= closed_angle < rearm_angle')
        if not 0.0 <= self.load_filter <= 1.0:
            raise ValueError(f'claw: load_filter {self.load_filter} s outside 0..1')
        if not self.slip_distance > 0.0:
            raise ValueError(f'claw: slip_distance must be > 0 m, got {self.slip_distance}')


DEFAULT_SHEAR, DEFAULT_PULL = ClawParams.shear_force, ClawParams.pull_force
PULL_SHEAR_RATIO = DEFAULT_PULL / DEFAULT_SHEAR


def grip_load(force, normal) -> tuple[float, float]:
    """(shear, pull-off) of a grip's force on the foot [N]; ``normal`` = outward unit surface normal.

    Pull-off is the part pulling the foot away from the bark, i.e. the bark's force on the foot
    pointing into the bark (negative along the normal); a push into the bark gives pull-off <= 0.
    """
    fx, fy, fz = force
    nx, ny, nz = normal
    fn = fx * nx + fy * ny + fz * nz
    sx, sy, sz = fx - fn * nx, fy - fn * ny, fz - fn * nz
    return math.sqrt(sx * sx + sy * sy + sz * sz), -fn


def load_ratio(shear: float, pull: float, p: ClawParams) -> float:
    """Where a (shear, pull-off) load sits on the limit ellipse: > 1 means beyond the grip's limit."""
    pull = max(pull, 0.0)
    return math.sqrt((shear / p.shear_force) ** 2 + (pull / p.pull_force) ** 2)


class ClawGrip:
    def __init__(self, params: ClawParams = ClawParams()):
        params.validate()
        self.p = params
        self.state = GripState.FREE
        self.slips = 0

    def update(self, angle: float, drive: float, surface_distance: float | None = None,
               anchor_separation: float = 0.0, overloaded: bool = False) -> str | None:
        """Advance the logic; returns 'grip', 'release', 'slip' or None (nothing happened).

        ``surface_distance``: finger tip to grippable bark [m] (None: none there); ``overloaded``:
        the grip's force has left its limit surface (``load_ratio`` > 1).
        """
        p = self.p
        if self.state == GripState.GRIPPING:
            if drive > 0:
                self.state = GripState.FREE
                return 'release'
            if overloaded or anchor_separation > p.slip_distance:
                self.state = GripState.SLIPPED
                self.slips += 1
                return 'slip'
            return None
        if self.state == GripState.SLIPPED:
            if angle >= p.rearm_angle:
                self.state = GripState.FREE
            return None
        if self.wants_surface(angle, drive) and surface_distance is not None and surface_distance <= p.reach:
            self.state = GripState.GRIPPING
            return 'grip'
        return None

    def wants_surface(self, angle: float, drive: float) -> bool:
        """True when a surface distance would decide a grip (saves the caller a distance query)."""
        return self.state == GripState.FREE and drive < -self.p.close_drive and angle > self.p.closed_angle
