"""Leg kinematics against the URDF and PyBullet."""


import numpy as np
import pybullet as pb
import pytest

from kamanbare_description import urdf_path
from kamanbare_description.kinematics import LegGeometry, forward, geometry_from_urdf, inverse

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
