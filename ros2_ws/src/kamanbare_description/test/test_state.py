"""The state publisher's ROS-free parts: input checks, leg odometry, the ground-truth frame, the throttle."""

import math

import numpy as np
import pytest

from kamanbare_description.kinematics import LegGeometry, inverse, quat_from_axis_angle
from kamanbare_description.names import claw_name, joint_name
from kamanbare_description.state import (
    GroundTruthFrame,
    LegOdometry,
    OdometryParams,
    Throttle,
    joint_positions,
    unit_quaternion,
)

G = LegGeometry()
SIDES = {1: (1, 1), 2: (1, -1), 3: (-1, 1), 4: (-1, -1)}


def stance(feet_base: dict, claws: dict) -> dict:
    """Joint positions that put each leg's foot at ``feet_base[leg]`` (base_link), claws as given."""
    out = {}
    for leg, (xb, yb, zb) in feet_base.items():
        fx, side = SIDES[leg]
        q = inverse(xb - fx * G.hip_x, side * yb - G.hip_y, zb, G)
        for j in (1, 2, 3):
            out[joint_name(leg, j)] = float(q[j - 1])
        out[claw_name(leg)] = claws.get(leg, 0.0)
    return out


def home(leg):
    fx, side = SIDES[leg]
    return np.array([fx * G.hip_x, side * (G.hip_y + G.a1 + G.a2), -G.a3])


def walk(odo, steps, step_base, swing=(), claws_open=0.8):
    """The body moves by ``step_base`` (base_link) per message; the feet of ``swing`` legs are in the air."""
    body = np.zeros(3)
    for _ in range(steps + 1):
        feet = {leg: home(leg) - body for leg in (1, 2, 3, 4)}
        odo.update_joints(stance(feet, {leg: claws_open for leg in swing}))
        body = body + step_base
    return odo


def test_a_level_body_moving_forward_is_followed():
    odo = walk(LegOdometry(G), 40, np.array([0.001, 0.0, 0.0]))
    np.testing.assert_allclose(odo.position, (0.040, 0.0, 0.0), atol=1e-9)
    assert odo.distance == pytest.approx(0.040) and odo.updates == 40


def test_the_imu_attitude_turns_the_motion_into_odom():
    odo = LegOdometry(G)
    assert odo.update_imu(quat_from_axis_angle((0, 1, 0), -math.pi / 2))   # nose up: body x = odom z (a wall)
    walk(odo, 30, np.array([0.002, 0.0, 0.0]))
    np.testing.assert_allclose(odo.position, (0.0, 0.0, 0.060), atol=1e-9)
    np.testing.assert_allclose(odo.orientation, quat_from_axis_angle((0, 1, 0), -math.pi / 2), atol=1e-12)


def test_the_imu_mounting_is_taken_out():
    mount = quat_from_axis_angle((0, 0, 1), 0.5)                   # imu_link yawed 0.5 rad on base_link
    odo = LegOdometry(G, imu_in_base=mount)
    odo.update_imu(mount)                                          # the IMU reads its own yaw: the body is level
    np.testing.assert_allclose(odo.orientation, (0, 0, 0, 1), atol=1e-12)


def test_swing_legs_do_not_count_and_too_few_supports_stop_the_estimate():
    odo = walk(LegOdometry(G), 20, np.array([0.001, 0.0, 0.0]), swing=(1, 4))   # 2 of 4 support: still moves
    assert odo.position[0] == pytest.approx(0.020)
    odo = walk(LegOdometry(G, OdometryParams(min_stance_legs=3)), 20, np.array([0.001, 0.0, 0.0]), swing=(1, 4))
    assert odo.updates == 0 and np.all(odo.position == 0.0)


def test_a_foot_jump_is_a_glitch():
    odo = LegOdometry(G)
    feet = {leg: home(leg) for leg in (1, 2, 3, 4)}
    odo.update_joints(stance(feet, {}))
    jumped = dict(feet)
    jumped[2] = feet[2] + (0.08, 0.0, 0.0)                         # one foot 8 cm in one message
    odo.update_joints(stance(jumped, {}))
    np.testing.assert_allclose(odo.position, 0.0, atol=1e-12)      # the other three did not move


def test_joint_positions_checks_its_input():
    assert joint_positions(['a', 'b'], [1.0, 2.0]) == ({'a': 1.0, 'b': 2.0}, '')
    got, why = joint_positions(['a', 'b', 'c'], [1.0, float('nan'), float('inf')])
    assert got == {'a': 1.0} and 'not finite' in why and 'b' in why
    assert joint_positions(['a'], [1.0, 2.0])[0] == {} and 'names but' in joint_positions(['a'], [1.0, 2.0])[1]
    assert joint_positions([f'j{i}' for i in range(65)], [0.0] * 65) == ({}, '65 names (at most 64)')


def test_bad_quaternions_are_ignored():
    odo = LegOdometry(G)
    for bad in ((0, 0, 0, 0), (float('nan'), 0, 0, 1), (1, 2, 3)):
        assert not odo.update_imu(bad)
    assert unit_quaternion((0, 0, 0, 2)).tolist() == [0, 0, 0, 1]
    np.testing.assert_allclose(odo.orientation, (0, 0, 0, 1))


def test_ground_truth_starts_at_the_odom_origin():
    gt = GroundTruthFrame()
    p, q = gt.pose((1.0, 2.0, 0.5), (0, 0, 0, 1))
    assert p.tolist() == [0.0, 0.0, 0.0]
    p, q = gt.pose((1.0, 2.0, 0.8), (0, 0, 0, 1))
    assert p.tolist() == pytest.approx([0.0, 0.0, 0.3])
    assert gt.pose((float('nan'), 0, 0), (0, 0, 0, 1)) is None


def test_throttle_by_message_time():
    th = Throttle(0.02)
    due = [t for t in np.arange(0.0, 0.1, 0.005) if th.due(round(float(t), 3))]
    assert due == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08])
    assert th.due(0.0)                                             # time went back (a restarted sim): publish
    assert all(Throttle(0.0).due(t) for t in (0.0, 0.0, 0.001))


def test_a_lifted_foot_is_in_the_swing_even_with_its_claw_closed():
    """The walk on flat ground keeps the claws closed: the swinging feet (lifted, moving forward) must not count."""
    def run(params):
        odo = LegOdometry(G, params)
        body = np.zeros(3)
        step = np.array([0.001, 0.0, 0.0])
        for k in range(31):
            feet = {leg: home(leg) - body for leg in (2, 3)}                      # supporting
            for leg in (1, 4):                                                     # swinging: lifted, forward
                feet[leg] = home(leg) + np.array([0.002 * k - 0.03, 0.0, 0.03])
            odo.update_joints(stance(feet, {}))
            body = body + step
        return odo.position[0]
    assert run(OdometryParams()) == pytest.approx(0.030)
    assert run(OdometryParams(lift_margin_m=0.0)) < 0.005                        # counted as support: cancelled
