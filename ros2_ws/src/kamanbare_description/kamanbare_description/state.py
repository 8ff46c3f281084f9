"""What the state publisher computes, without ROS: joint positions checked, the robot's own estimate
of its pose in ``odom`` (REP 105), and the sim's ground truth on a frame of its own.

``odom -> base_link`` is the robot's own estimate, continuous and drifting, as REP 105 asks:

* **Position: leg odometry.** A leg supports the body while its claw is not open (claw position at
  or below ``claw_support_max_rad``, the rule of Mission Control's gait odometry) and its foot is
  not lifted: no more than ``lift_margin_m`` farther from the surface, along the body normal, than
  the lowest such foot (a gait that keeps the claws closed through the swing, the walk on flat
  ground, lifts the swinging foot instead; 0 turns this test off). Its foot then
  stays where it is on the surface, so between two ``joint_states`` the body moves by minus the
  mean displacement of the supporting feet, computed in base_link with the one leg kinematics
  (``forward`` and ``foot_in_base`` of :mod:`kamanbare_description.kinematics`), when at least ``min_stance_legs`` legs
  support in both messages; a foot that jumps farther than ``max_foot_step_m`` is a glitch and left
  out. The displacement is turned into ``odom`` with the attitude below and summed.
* **Attitude: the IMU.** The ``imu`` orientation (``imu_link`` in the IMU's reference frame, z up
  along gravity) turned into base_link's through the URDF's ``imu_joint``; before the first IMU
  message the attitude is level.
* Why not Mission Control's ``mission/height``: it is the same leg odometry reduced to one number
  (distance times the sine of a configured surface pitch), not a pose, and it is NaN after a fall.
  Here the full 3-D displacement is integrated instead, from the same joint data and support rule.
* Not seen: a slipping claw or foot, bark that gives way, the IMU's yaw drift on a real robot. The
  sim's truth is never used for it.

In the sim, ``odom -> ground_truth/base_link`` is the true body pose (``ground_truth/odom``) moved
so that it starts where the estimate starts (both at the odom origin, at the first messages), so
the distance between the two frames is the estimate's error.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from . import model
from .kinematics import LegGeometry, forward, quat_mul, quat_rotate
from .names import claw_name, joint_name

MAX_NAMES = 64     # a JointState longer than this is rejected (the robot has 16 channels)
LEG_CHANNELS = tuple((leg, (joint_name(leg, 1), joint_name(leg, 2), joint_name(leg, 3), claw_name(leg)))
                     for leg in (1, 2, 3, 4))
FRONT = np.array([0.0] + [model.LEG_SIDES[leg][0] for leg in (1, 2, 3, 4)])   # indexed by leg 1..4
SIDE = np.array([0.0] + [model.LEG_SIDES[leg][1] for leg in (1, 2, 3, 4)])


def joint_positions(names, positions) -> tuple[dict, str]:
    """(name -> position of every finite entry, the reason when something was left out or '')."""
    names, positions = list(names), list(positions)
    if len(names) > MAX_NAMES:
        return {}, f'{len(names)} names (at most {MAX_NAMES})'
    if len(names) != len(positions):
        return {}, f'{len(names)} names but {len(positions)} positions'
    out, bad = {}, []
    for n, v in zip(names, positions):
        try:
            v = float(v)
        except (TypeError, ValueError):
            bad.append(str(n))
            continue
        if not isinstance(n, str) or not math.isfinite(v):
            bad.append(str(n))
            continue
        out[n] = v
    return out, (f'not finite: {", ".join(bad[:4])}' if bad else '')


def unit_quaternion(q) -> np.ndarray | None:
    """``q`` (x, y, z, w) normalised, or None when it is not finite or has no length."""
    q = np.asarray(q, float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        return None
    n = float(np.linalg.norm(q))
    return q / n if n > 1e-6 else None


def quat_conj(q) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


@dataclass
class OdometryParams:
    claw_support_max_rad: float = 0.7   # as Mission Control's gait odometry: the swing opens to 0.8 rad
    min_stance_legs: int = 2
    max_foot_step_m: float = 0.05       # a supporting foot moving farther between two messages: a glitch
    lift_margin_m: float = 0.005        # a foot this much above the lowest supporting one is in the swing


class LegOdometry:
    """``odom -> base_link`` from joint_states (leg odometry) and the IMU's attitude."""

    def __init__(self, geometry: LegGeometry | None = None, params: OdometryParams | None = None,
                 imu_in_base=(0.0, 0.0, 0.0, 1.0)):
        self.g = geometry or LegGeometry()
        self.p = params or OdometryParams()
        self.imu_to_base = quat_conj(unit_quaternion(imu_in_base))
        self.position = np.zeros(3)
        self.orientation = np.array([0.0, 0.0, 0.0, 1.0])
        self.distance = 0.0            # path length of the body [m]
        self.updates = 0
        self._prev: dict | None = None

    def update_imu(self, orientation) -> bool:
        """Take an IMU orientation (x, y, z, w) of imu_link; False (ignored) when it is not a rotation."""
        q = unit_quaternion(orientation)
        if q is None:
            return False
        self.orientation = quat_mul(q, self.imu_to_base)
        return True

    def feet(self, positions: dict) -> dict:
        """leg -> (foot in base_link, supporting) for every leg whose three joints and claw are given."""
        legs, q = [], []
        for leg, names in LEG_CHANNELS:
            try:
                q.append([positions[n] for n in names])
            except KeyError:
                continue
            legs.append(leg)
        if not legs:
            return {}
        q = np.array(q, float)
        x, y, z = forward(q[:, 0], q[:, 1], q[:, 2], self.g)             # every leg in one call
        fx, side = FRONT[legs], SIDE[legs]
        feet = np.column_stack([fx * self.g.hip_x + x, side * (self.g.hip_y + y), z])
        ok = q[:, 3] <= self.p.claw_support_max_rad
        if ok.any() and self.p.lift_margin_m > 0.0:
            ok &= feet[:, 2] <= feet[ok, 2].min() + self.p.lift_margin_m
        return {leg: (feet[i], bool(ok[i])) for i, leg in enumerate(legs)}

    def update_joints(self, positions: dict) -> bool:
        """Take one joint_states (name -> position); True when the body was moved."""
        feet = self.feet(positions)
        prev, self._prev = self._prev, feet
        if prev is None:
            return False
        both = [leg for leg, (_, support) in feet.items() if support and leg in prev and prev[leg][1]]
        if not both:
            return False
        steps = np.array([feet[leg][0] - prev[leg][0] for leg in both])
        steps = steps[np.einsum('ij,ij->i', steps, steps) <= self.p.max_foot_step_m ** 2]
        if len(steps) < max(1, self.p.min_stance_legs):
            return False
        d = quat_rotate(self.orientation, -steps.mean(axis=0))
        self.position = self.position + d
        self.distance += math.sqrt(float(d @ d))
        self.updates += 1
        return True


class GroundTruthFrame:
    """The sim's true body pose moved to start at the odom origin (the estimate's start)."""

    def __init__(self):
        self.origin: np.ndarray | None = None

    def pose(self, position, orientation):
        """(xyz in odom, xyzw) for the sim's true pose, or None when it is not finite."""
        p = np.asarray(position, float)
        q = unit_quaternion(orientation)
        if p.shape != (3,) or not np.all(np.isfinite(p)) or q is None:
            return None
        if self.origin is None:
            self.origin = p.copy()
        return p - self.origin, q


class Throttle:
    """At most one publication every ``period`` seconds of message time (0: every message)."""

    def __init__(self, period: float):
        self.period = float(period)
        self.last: float | None = None

    def due(self, t: float) -> bool:
        if self.last is not None and self.period > 0.0 and self.last <= t < self.last + self.period:
            return False
        self.last = t
        return True
