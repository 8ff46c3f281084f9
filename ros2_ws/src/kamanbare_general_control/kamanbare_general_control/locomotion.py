"""From a velocity command (geometry_msgs/Twist) to CPG speed and per-leg stride (ROS-free).

The law is that of a differential drive, with the CPG as the wheels. Each side's stride speed is
``v_side = v -/+ omega_z * track / 2`` (left/right; REP 103: x forward, positive yaw turns left).
The faster side sets the rhythm; both sides scale their hip amplitude to their own speed:

    r      = max(|v_left|, |v_right|) / nominal_speed        (speed ratio, capped at max_ratio)
    period = nominal_period / sqrt(r)                         (Tr and Ta scaled at their ratio)
    gain_k = hip_gain * sqrt(r) * v_side(k) / max(|v_left|, |v_right|)

so the stride frequency and the stride length each carry the square root of the speed change,
and their product (the speed) follows the command. A negative side speed gives a negative hip
gain: that side's feet sweep forward in stance, so the robot walks backwards or turns in place.
Below ``stand_speed`` on both sides the robot stands: the CPG is held and every leg goes to its
stance posture with its claw closed.

``nominal_speed`` is the body speed the paper-tuned CPG reaches on flat ground with hip_gain 1
(measured in the sim, see the README); ``track`` the lateral distance between left and right feet.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

LEFT = np.array([True, False, True, False])  # LEG1 FL, LEG2 FR, LEG3 RL, LEG4 RR


@dataclass
class LocomotionParams:
    nominal_speed: float = 0.05   # m/s at nominal_period and hip_gain
    nominal_period: float = 2.064  # s, the paper-tuned network's period
    track: float = 0.30           # m between left and right feet
    max_ratio: float = 4.0        # largest speed ratio (period halves, amplitude doubles)
    min_ratio: float = 0.05       # smallest speed ratio for which it still steps
    stand_speed: float = 1e-3     # m/s: slower than this on both sides means stand still


@dataclass
class Gait:
    standing: bool
    time_scale: float             # multiply Tr and Ta by this (period = nominal * time_scale)
    hip_gain: np.ndarray          # per leg LEG1..LEG4


def command_to_gait(v: float, omega: float, hip_gain: float, p: LocomotionParams) -> Gait:
    if not (math.isfinite(v) and math.isfinite(omega)):
        raise ValueError(f'velocity command must be finite, got linear.x={v}, angular.z={omega}')
    v_left = v - omega * p.track / 2.0
    v_right = v + omega * p.track / 2.0
    fastest = max(abs(v_left), abs(v_right))
    if fastest < p.stand_speed:
        return Gait(True, 1.0, np.zeros(4))
    r = min(max(fastest / p.nominal_speed, p.min_ratio), p.max_ratio)
    side = np.where(LEFT, v_left, v_right) / fastest
    return Gait(False, 1.0 / math.sqrt(r), hip_gain * math.sqrt(r) * side)
