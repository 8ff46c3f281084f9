"""DC motor + gearbox + H-bridge model of one motor-board channel (ROS-free, vectorised over channels).

Chain per channel (the paper's board: MSP430F149 + L298 H-bridge, one DC gearmotor per joint):

    duty d in [-1, 1]  ->  H-bridge:  V = d * max(V_batt - V_drop, 0)        (L298 saturation drop)
    motor:   i = (V - Ke * N * w) / R          (w: joint = gearbox output speed, rad/s)
    output:  tau = N * eta * Kt * i - tau_c * sign(w) - b_v * w

SI units, so Ke [V s/rad] = Kt [N m/A]. At a given voltage the output torque is a straight line in
the speed: ``tau = tau0(V) - b * w`` with ``b = N^2 eta Kt Ke / R + b_v`` (back-EMF braking plus
viscous friction) and ``tau0 = N eta Kt V / R`` less the Coulomb friction ``tau_c`` in the drive
direction. ``stall_torque``, ``no_load_speed`` and ``line`` give that line; the simulator realises
it as an implicit velocity motor (see ``core.py``). Duty 0 = both low-side switches on (the L298
"fast motor stop"), so an unpowered joint is braked by its back-EMF.

Every constant is the project's own assumption (the paper gives no motor data): a 12 V-class
gearmotor of about 2 N m stall torque for the joints, a smaller one for the claws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotorParams:
    kt: float = 0.0095            # torque constant = back-EMF constant [N m/A = V s/rad]
    resistance: float = 5.0       # winding resistance [ohm]
    gear_ratio: float = 150.0     # N
    efficiency: float = 0.70      # gearbox efficiency eta
    coulomb_friction: float = 0.05  # tau_c at the output [N m]
    viscous_friction: float = 0.01  # b_v at the output [N m s/rad]
    hbridge_drop: float = 1.8     # L298 saturation voltage, both switches [V]


JOINT_MOTOR = MotorParams()
CLAW_MOTOR = MotorParams(kt=0.005, resistance=10.0, gear_ratio=200.0, efficiency=0.65,
                         coulomb_friction=0.02, viscous_friction=0.002)


def hbridge_voltage(duty, battery_voltage, params: MotorParams = JOINT_MOTOR):
    """Mean voltage across the motor for PWM duty in [-1, 1] (clipped) and the battery voltage."""
    d = np.clip(np.asarray(duty, dtype=float), -1.0, 1.0)
    return d * max(float(battery_voltage) - params.hbridge_drop, 0.0)


def current(voltage, speed, params: MotorParams = JOINT_MOTOR):
    """Winding current [A] at motor voltage and joint (output) speed [rad/s]."""
    return (np.asarray(voltage, float) - params.kt * params.gear_ratio * np.asarray(speed, float)) / params.resistance


def back_emf(speed, params: MotorParams = JOINT_MOTOR):
    """Back-EMF [V] at joint (output) speed."""
    return params.kt * params.gear_ratio * np.asarray(speed, float)


def damping(params: MotorParams = JOINT_MOTOR) -> float:
    """Slope b of the torque-speed line at the output [N m s/rad]."""
    p = params
    return p.gear_ratio ** 2 * p.efficiency * p.kt * p.kt / p.resistance + p.viscous_friction


def drive_torque(voltage, params: MotorParams = JOINT_MOTOR):
    """Output torque at zero speed before friction, N eta Kt V / R."""
    p = params
    return p.gear_ratio * p.efficiency * p.kt * np.asarray(voltage, float) / p.resistance


def output_torque(voltage, speed, params: MotorParams = JOINT_MOTOR):
    """Joint torque [N m]. At zero speed friction opposes the drive up to tau_c (stiction)."""
    p = params
    w = np.asarray(speed, float)
    tm = drive_torque(voltage, p) - (damping(p) - p.viscous_friction) * w
    fric = np.where(w != 0, p.coulomb_friction * np.sign(w), np.clip(tm, -p.coulomb_friction, p.coulomb_friction))
    return tm - fric - p.viscous_friction * w


def line(voltage, params: MotorParams = JOINT_MOTOR):
    """(tau0, b) of the torque-speed line tau = tau0 - b*w in the drive direction (friction included)."""
    t = drive_torque(voltage, params)
    t0 = np.sign(t) * np.maximum(np.abs(t) - params.coulomb_friction, 0.0)
    return t0, damping(params)


def stall_torque(voltage, params: MotorParams = JOINT_MOTOR):
    """Torque the joint delivers held still [N m] (drive direction, friction subtracted)."""
    return line(voltage, params)[0]


def no_load_speed(voltage, params: MotorParams = JOINT_MOTOR):
    """Joint speed with no load [rad/s]: where the torque-speed line crosses zero."""
    t0, b = line(voltage, params)
    return t0 / b
