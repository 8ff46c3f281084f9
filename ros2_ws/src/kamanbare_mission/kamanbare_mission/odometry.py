"""Height on the tree from the robot's own joint sensors (gait odometry), without ROS.

How the estimate is made (and what it cannot see):

* A leg whose claw is closed (claw position <= ``claw_closed_max_rad``; 0 = closed) grips the bark,
  so its foot is fixed to the tree. The hip joint jk1 swings the leg about the body normal; with the
  foot at reach ``r`` from the hip axis, the foot's position along the body's forward axis is
  ``r * sin(theta_k1)``. While the foot is fixed, the body therefore advances by
  ``-r * (sin(theta_now) - sin(theta_before))`` between two joint_states messages.
* The body's advance is the mean of that over the legs that grip in both messages, and only when at
  least ``min_stance_legs`` grip (otherwise the robot is not supported and nothing is integrated).
  A jump larger than ``max_step_rad`` in one leg between two messages is treated as a glitch.
* Height = ``initial_height_m + distance * sin(surface_pitch_rad)`` (pitch pi/2: a vertical trunk,
  forward is up).
* ``r`` (``leg_reach_m``) is a fixed assumption, not measured: knee and hip-elevation angles change
  the true reach. Claw slip, bark that gives way and a wrong pitch are invisible to it, and errors
  accumulate with distance (dead reckoning). The sim's ground truth is never used.
* Swing-to-stance transitions are counted per leg as strides (a cross-check: distance / strides is
  the stride length).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

HIPS = ('j11', 'j21', 'j31', 'j41')
CLAWS = ('claw1', 'claw2', 'claw3', 'claw4')


@dataclass
class GaitOdometry:
    leg_reach_m: float = 0.15
    claw_closed_max_rad: float = 0.1
    surface_pitch_rad: float = math.pi / 2
    initial_height_m: float = 0.0
    min_stance_legs: int = 2
    max_step_rad: float = 0.5
    distance_m: float = 0.0
    strides: list = field(default_factory=lambda: [0, 0, 0, 0])
    samples: int = 0
    ignored: int = 0
    _prev: list | None = None

    @property
    def height_m(self) -> float:
        return self.initial_height_m + self.distance_m * math.sin(self.surface_pitch_rad)

    def update(self, names, positions) -> float:
        """Feed one joint_states message (names and positions); return the height estimate [m]."""
        index = {n: i for i, n in enumerate(names)}
        try:
            legs = []
            for hip, claw in zip(HIPS, CLAWS):
                theta = float(positions[index[hip]])
                claw_pos = float(positions[index[claw]])
                if not (math.isfinite(theta) and math.isfinite(claw_pos)):
                    raise ValueError
                legs.append((theta, claw_pos <= self.claw_closed_max_rad))
        except (KeyError, IndexError, ValueError, TypeError):
            self.ignored += 1
            return self.height_m
        self.samples += 1
        if self._prev is not None:
            moves = []
            for k, ((theta, grip), (theta0, grip0)) in enumerate(zip(legs, self._prev)):
                if grip and not grip0:
                    self.strides[k] += 1
                if grip and grip0 and abs(theta - theta0) <= self.max_step_rad:
                    moves.append(-self.leg_reach_m * (math.sin(theta) - math.sin(theta0)))
            if len(moves) >= self.min_stance_legs:
                self.distance_m += sum(moves) / len(moves)
        self._prev = legs
        return self.height_m

    def snapshot(self) -> dict:
        return {'height_m': self.height_m, 'distance_m': self.distance_m, 'strides': list(self.strides),
                'method': 'gait odometry (hip angle x leg reach over gripping legs)'}
