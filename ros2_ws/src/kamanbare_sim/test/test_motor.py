"""DC motor + gearbox + H-bridge model: stall torque, no-load speed, back-EMF, currents."""

import math

import numpy as np
import pytest

from kamanbare_sim import motor
from kamanbare_sim.motor import CLAW_MOTOR, JOINT_MOTOR, MotorParams

P = MotorParams(kt=0.01, resistance=4.0, gear_ratio=100.0, efficiency=0.8, coulomb_friction=0.1,
                viscous_friction=0.02, hbridge_drop=2.0)


def test_hbridge_voltage_is_duty_times_battery_less_the_drop():
    assert motor.hbridge_voltage(0.5, 12.0, P) == pytest.approx(5.0)
    assert motor.hbridge_voltage(-1.0, 12.0, P) == pytest.approx(-10.0)
    assert motor.hbridge_voltage(3.0, 12.0, P) == pytest.approx(10.0)       # duty clipped to 1
    assert motor.hbridge_voltage(1.0, 1.5, P) == 0.0                        # below the drop: nothing


def test_stall_torque_by_hand():
    # N eta Kt V / R - tau_c = 100 * 0.8 * 0.01 * 10 / 4 - 0.1 = 1.9 N m
    assert motor.stall_torque(10.0, P) == pytest.approx(1.9)
    assert motor.output_torque(10.0, 0.0, P) == pytest.approx(1.9)
    assert motor.stall_torque(-10.0, P) == pytest.approx(-1.9)
    assert motor.current(10.0, 0.0, P) == pytest.approx(2.5)               # V / R


def test_no_load_speed_is_where_the_torque_vanishes():
    w0 = motor.no_load_speed(10.0, P)
    # b = N^2 eta Kt Ke / R + b_v = 10000 * 0.8 * 1e-4 / 4 + 0.02 = 0.22
    assert motor.damping(P) == pytest.approx(0.22)
    assert w0 == pytest.approx(1.9 / 0.22)
    assert motor.output_torque(10.0, w0, P) == pytest.approx(0.0, abs=1e-12)
    # ideal motor (no friction, no drop, eta 1): no-load speed = V / (Ke N)
    ideal = MotorParams(kt=0.01, resistance=4.0, gear_ratio=100.0, efficiency=1.0, coulomb_friction=0.0,
                        viscous_friction=0.0, hbridge_drop=0.0)
    assert motor.no_load_speed(10.0, ideal) == pytest.approx(10.0 / (0.01 * 100))


def test_back_emf_reduces_current_and_torque_linearly():
    assert motor.back_emf(5.0, P) == pytest.approx(0.01 * 100 * 5.0)
    assert motor.current(10.0, 5.0, P) == pytest.approx((10.0 - 5.0) / 4.0)
    t = [float(motor.output_torque(10.0, w, P)) for w in (1.0, 2.0, 3.0)]
    assert t[0] - t[1] == pytest.approx(motor.damping(P)) and t[1] - t[2] == pytest.approx(motor.damping(P))
    # back-driven faster than no-load speed the motor brakes (generates)
    assert motor.current(10.0, 20.0, P) < 0 and motor.output_torque(10.0, 20.0, P) < 0


def test_stiction_never_exceeds_the_drive():
    small = 0.02  # volts: drive torque below the Coulomb friction -> no motion, no torque out
    assert motor.output_torque(small, 0.0, P) == pytest.approx(0.0)
    assert motor.stall_torque(small, P) == 0.0


def test_project_motors_are_plausible():
    v = motor.hbridge_voltage(1.0, 11.1, JOINT_MOTOR)
    assert 1.5 < motor.stall_torque(v, JOINT_MOTOR) < 2.5            # N m at the joint
    assert 4.0 < motor.no_load_speed(v, JOINT_MOTOR) < 8.0           # rad/s
    assert motor.current(v, 0.0, JOINT_MOTOR) < 2.0                  # L298: 2 A per channel
    vc = motor.hbridge_voltage(1.0, 11.1, CLAW_MOTOR)
    assert 0.3 < motor.stall_torque(vc, CLAW_MOTOR) < 1.0
    assert not math.isnan(float(np.sum(motor.line(vc, CLAW_MOTOR)[0])))
