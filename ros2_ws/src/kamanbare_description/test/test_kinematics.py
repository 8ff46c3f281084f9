"""The one kinematics: leg FK/IK, the URDF tree, against each other and against PyBullet."""


import numpy as np
import pybullet as pb
import pytest

from kamanbare_description import urdf_path
from kamanbare_description.kinematics import (
    LegGeometry,
    RobotTree,
    foot_in_base,
    forward,
    geometry_from_urdf,
    inverse,
    quat_from_axis_angle,
    quat_from_rpy,
    quat_mul,
    quat_rotate,
)
from kamanbare_description.names import CHANNELS, claw_name, joint_name

URDF = urdf_path()


def test_geometry_matches_the_urdf():
    assert geometry_from_urdf(URDF.read_text()) == LegGeometry()


def test_zero_pose():
    x, y, z = forward(0.0, 0.0, 0.0)
    assert (float(x), float(y), float(z)) == pytest.approx((0.0, 0.14, -0.12))


def test_inverse_round_trips():
    rng = np.random.default_rng(0)
    q = np.column_stack([rng.uniform(-0.8, 0.8, 200), rng.uniform(-0.6, 1.0, 200), rng.uniform(-0.8, 1.2, 200)])
    x, y, z = forward(q[:, 0], q[:, 1], q[:, 2])
    q1, q2, q3 = inverse(x, y, z)
    np.testing.assert_allclose(np.column_stack([q1, q2, q3]), q, atol=1e-9)


def test_out_of_reach():
    with pytest.raises(ValueError, match='out of reach'):
        inverse(0.0, 0.5, 0.0)


def test_forward_matches_pybullet():
    c = pb.connect(pb.DIRECT)
    try:
        robot = pb.loadURDF(str(URDF), physicsClientId=c)
        n = pb.getNumJoints(robot, physicsClientId=c)
        idx = {pb.getJointInfo(robot, i, physicsClientId=c)[1].decode(): i for i in range(n)}
        q = (0.3, 0.4, -0.2)
        for name, v in zip(('j11', 'j12', 'j13'), q):
            pb.resetJointState(robot, idx[name], v, physicsClientId=c)
        claw = pb.getLinkState(robot, idx['claw1'], computeForwardKinematics=True, physicsClientId=c)
        tip = np.array(claw[4])  # the claw joint frame = the canela tip = the foot centre
        hip = np.array([0.11, 0.08, 0.0])  # LEG1 hip in base_link; its local y (outward) is base +y
        x, y, z = forward(*q)
        np.testing.assert_allclose(tip - hip, [float(x), float(y), float(z)], atol=1e-6)
    finally:
        pb.disconnect(c)


def random_angles(rng, n):
    g = LegGeometry()
    return np.column_stack([rng.uniform(-g.q1_limit, g.q1_limit, n), rng.uniform(*g.q2_limits, n),
                            rng.uniform(*g.q3_limits, n)])


def test_the_urdf_tree_and_the_leg_kinematics_place_every_foot_alike():
    tree = RobotTree.from_urdf(URDF.read_text())
    rng = np.random.default_rng(1)
    for leg in (1, 2, 3, 4):
        for q in random_angles(rng, 25):
            positions = {joint_name(leg, j + 1): v for j, v in enumerate(q)}
            positions[claw_name(leg)] = float(rng.uniform(0.0, 1.2))       # the claw turns; its origin does not move
            t, _ = tree.link_pose(f'claw_{leg}', positions)
            # the URDF writes 6 significant digits (the hip yaw 1.5708 for pi/2): 1 µm
            np.testing.assert_allclose(t, foot_in_base(leg, *q), atol=1e-6)


def test_inverse_of_foot_in_base_for_every_leg():
    rng = np.random.default_rng(2)
    g = LegGeometry()
    for leg, (fx, side) in ((1, (1, 1)), (2, (1, -1)), (3, (-1, 1)), (4, (-1, -1))):
        # where the foot stays outward of the hip (radial reach > 0), as in test_inverse_round_trips
        q = np.column_stack([rng.uniform(-0.8, 0.8, 50), rng.uniform(-0.6, 1.0, 50), rng.uniform(-0.8, 1.2, 50)])
        xb, yb, zb = foot_in_base(leg, q[:, 0], q[:, 1], q[:, 2])
        back = inverse(xb - fx * g.hip_x, side * yb - g.hip_y, zb)
        np.testing.assert_allclose(np.column_stack(back), q, atol=1e-9)


def test_every_link_matches_pybullet():
    tree = RobotTree.from_urdf(URDF.read_text())
    rng = np.random.default_rng(3)
    c = pb.connect(pb.DIRECT)
    try:
        robot = pb.loadURDF(str(URDF), useFixedBase=True, physicsClientId=c)
        n = pb.getNumJoints(robot, physicsClientId=c)
        info = [pb.getJointInfo(robot, i, physicsClientId=c) for i in range(n)]
        idx = {i[1].decode(): i[0] for i in info}
        link_of = {i[12].decode(): i[0] for i in info}
        positions = {name: float(rng.uniform(-0.7, 0.7)) for name in CHANNELS}
        for name, v in positions.items():
            pb.resetJointState(robot, idx[name], v, physicsClientId=c)
        for link, i in link_of.items():
            state = pb.getLinkState(robot, i, computeForwardKinematics=True, physicsClientId=c)
            t, q = tree.link_pose(link, positions)
            np.testing.assert_allclose(t, state[4], atol=1e-6, err_msg=link)     # the link frame (URDF origin)
            assert abs(float(np.dot(q, state[5]))) == pytest.approx(1.0, abs=1e-6), link
    finally:
        pb.disconnect(c)


def test_quaternion_helpers():
    q = quat_from_rpy(0.0, 0.0, np.pi / 2)
    np.testing.assert_allclose(quat_rotate(q, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0), atol=1e-12)
    a = quat_from_axis_angle((0, 0, 2.0), 0.3)
    np.testing.assert_allclose(quat_mul(a, a), quat_from_axis_angle((0, 0, 1), 0.6), atol=1e-12)
    r = quat_from_rpy(0.1, -0.4, 1.2)
    yaw, pitch, roll = (quat_from_axis_angle(ax, v) for ax, v in (((0, 0, 1), 1.2), ((0, 1, 0), -0.4),
                                                                   ((1, 0, 0), 0.1)))
    np.testing.assert_allclose(r, quat_mul(yaw, quat_mul(pitch, roll)), atol=1e-12)
    with pytest.raises(ValueError):
        quat_from_axis_angle((0, 0, 0), 1.0)


@pytest.mark.parametrize('urdf, reason', [
    ('not xml <', 'not XML'),
    ('<model/>', 'not <robot>'),
    ('<robot><link name="a"/><link name="b"/></robot>', 'one tree'),
    ('<robot><link name="a"/><link name="b"/><joint name="j" type="floating"><parent link="a"/>'
     '<child link="b"/></joint></robot>', 'not supported'),
    ('<robot><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/>'
     '<child link="b"/></joint></robot>', 'needs <limit>'),
    ('<robot><link name="a"/><joint name="j" type="fixed"><parent link="a"/><child link="c"/></joint></robot>',
     'do not exist'),
    ('<robot><link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
     '<origin xyz="0 nan 0"/></joint></robot>', 'finite'),
])
def test_bad_urdf_is_refused_with_the_reason(urdf, reason):
    with pytest.raises(ValueError, match=reason):
        RobotTree.from_urdf(urdf)
