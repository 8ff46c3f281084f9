"""Height on the tree from the robot's own joint sensors (gait odometry), without ROS.

How the estimate is made (and what it cannot see):

* A leg supports the body while its claw is not open: claw position <= ``claw_support_max_rad``
  (0 = closed; the gait opens a claw to about 0.8 rad for the swing, and a claw gripping bark stops
  part-way, above 0). Its foot is then fixed to the surface.
* The foot's position along the body's forward axis follows from the leg's own joint angles with
  the robot's one leg kinematics (``kamanbare_description.kinematics.forward``, the URDF's link
  lengths): reach ``r = a1 + a2*cos(q2) - a3*sin(q3 - q2)`` from the hip axis, forward position
  ``x = r * sin(q1)`` (signs as in kamanbare_description.names: q1 > 0 foot forward,
  q2 > 0 foot lifted, q3 > 0 knee flexed). While the foot is fixed the body advances by ``-dx``.
* The body's advance between two joint_states messages is the mean of ``-dx`` over the legs that
  support in both, and only when at least ``min_stance_legs`` do (otherwise the robot is not
  supported and nothing is integrated). A hip jump larger than ``max_step_rad`` between two
  messages is treated as a glitch.
* Height = ``initial_height_m + distance * sin(surface_pitch_rad)`` (pitch pi/2: a vertical trunk,
  forward is up).
* Not seen: claw or foot slip, bark that gives way, a wrong pitch, a body not parallel to the
  surface; the lengths are the model's, not measured. Errors accumulate with distance (dead
  reckoning). The sim's ground truth is never used.
* Swing-to-stance transitions are counted per leg as strides (a cross-check: distance / strides is
  the stride length).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

from kamanbare_description.kinematics import LegGeometry, forward
from kamanbare_description.names import CLAWS, HIPS, joint_name


def foot_forward(q1: float, q2: float, q3: float, g: LegGeometry | None = None) -> float:
    """Forward position of the foot from the hip axis [m] (the description's leg kinematics)."""
    return float(forward(q1, q2, q3, g or LegGeometry())[0])


@dataclass
class GaitOdometry:
    geometry: LegGeometry = field(default_factory=LegGeometry)
    claw_support_max_rad: float = 0.7   # the swing opens to 0.8 rad; bark stops a gripping claw below 0.6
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

    def update(self, names, positions, count: bool = True) -> float:
        """Feed one joint_states message (names and positions); return the height estimate [m].
        ``count`` False: the legs' motion is not the gait's (a mount or dismount sequence moves the feet
        and the body its own way): the posture is taken as the new reference, the estimate stays."""
        index = {n: i for i, n in enumerate(names)}
        try:
            legs = []
            for k, (hip, claw) in enumerate(zip(HIPS, CLAWS), start=1):
                q1 = float(positions[index[hip]])
                j2, j3 = joint_name(k, 2), joint_name(k, 3)
                q2 = float(positions[index[j2]]) if j2 in index else 0.0
                q3 = float(positions[index[j3]]) if j3 in index else 0.0
                claw_pos = float(positions[index[claw]])
                if not all(math.isfinite(v) for v in (q1, q2, q3, claw_pos)):
                    raise ValueError
                x = foot_forward(q1, q2, q3, self.geometry)
                legs.append((q1, x, claw_pos <= self.claw_support_max_rad))
        except (KeyError, IndexError, ValueError, TypeError):
            self.ignored += 1
            return self.height_m
        self.samples += 1
        if self._prev is not None and count:
            moves = []
            for k, ((q1, x, grip), (q1_0, x0, grip0)) in enumerate(zip(legs, self._prev)):
                if grip and not grip0:
                    self.strides[k] += 1
                if grip and grip0 and abs(q1 - q1_0) <= self.max_step_rad:
                    moves.append(-(x - x0))
            if len(moves) >= self.min_stance_legs:
                self.distance_m += sum(moves) / len(moves)
        self._prev = legs
        return self.height_m

    def restart(self, height_m: float):
        """Start the estimate again at ``height_m`` (e.g. after a fall, from the operator's word)."""
        self.initial_height_m, self.distance_m, self._prev = float(height_m), 0.0, None

    def snapshot(self) -> dict:
        return {'height_m': self.height_m, 'distance_m': self.distance_m, 'strides': list(self.strides),
                'method': 'gait odometry (foot kinematics over supporting legs)'}
