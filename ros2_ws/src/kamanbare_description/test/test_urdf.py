"""The installed urdf/kamanbare.urdf: valid for check_urdf, generated from model.py, loads in PyBullet as documented."""

import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as pb
import pytest

from kamanbare_description import model, urdf_path
from kamanbare_description.names import CHANNELS, CLAWS, JOINTS

URDF = urdf_path()


def test_committed_urdf_is_the_generator_output():
    assert URDF.read_text() == model.urdf_xml(), (
        'regenerate: python -m kamanbare_description.model > ros2_ws/src/kamanbare_description/urdf/kamanbare.urdf')


def test_check_urdf_passes():
    tool = shutil.which('check_urdf')
    if tool is None:
        pytest.fail('check_urdf not installed (apt install liburdfdom-tools; scripts/setup does it as root)')
    proc = subprocess.run([tool, str(URDF)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'robot name is: kamanbare' in proc.stdout


def test_masses_and_inertias_are_physical():
    root = ET.parse(URDF).getroot()
    total = 0.0
    for link in root.iter('link'):
        inertial = link.find('inertial')
        assert inertial is not None, f'{link.get("name")} has no inertial'
        m = float(inertial.find('mass').get('value'))
        i = inertial.find('inertia')
        ixx, iyy, izz = (float(i.get(k)) for k in ('ixx', 'iyy', 'izz'))
        assert m > 0 and min(ixx, iyy, izz) > 0
        assert ixx + iyy >= izz and iyy + izz >= ixx and ixx + izz >= iyy   # triangle inequality
        total += m
    assert 2.0 <= total <= 3.0
    assert total == pytest.approx(model.total_mass())


@pytest.fixture
def robot():
    c = pb.connect(pb.DIRECT)
    body = pb.loadURDF(str(URDF), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
    yield c, body
    pb.disconnect(c)


def test_pybullet_joints_and_limits(robot):
    c, body = robot
    info = {pb.getJointInfo(body, j, physicsClientId=c)[1].decode(): pb.getJointInfo(body, j, physicsClientId=c)
            for j in range(pb.getNumJoints(body, physicsClientId=c))}
    revolute = sorted(n for n, i in info.items() if i[2] == pb.JOINT_REVOLUTE)
    assert revolute == sorted(CHANNELS)
    for name in JOINTS:
        lo, hi = model.LIMITS[int(name[2])]
        assert info[name][8:10] == pytest.approx((lo, hi))
        assert info[name][10] == pytest.approx(model.EFFORT[int(name[2])])
    for name in CLAWS:
        assert info[name][8:10] == pytest.approx(model.LIMITS['claw'])
        assert info[name][8] == 0.0                   # 0 = closed is the lower end of the course


def test_sign_conventions_of_robot_names(robot):
    """+jk1 foot forward (+x), +jk2 foot up (+z), +jk3 foot towards the body, +claw opens outward."""
    c, body = robot
    ids = {pb.getJointInfo(body, j, physicsClientId=c)[1].decode(): j
           for j in range(pb.getNumJoints(body, physicsClientId=c))}
    links = {pb.getJointInfo(body, j, physicsClientId=c)[12].decode(): j
             for j in range(pb.getNumJoints(body, physicsClientId=c))}

    def foot(leg):
        return np.array(pb.getLinkState(body, links[f'claw_{leg}'], computeForwardKinematics=True,
                                        physicsClientId=c)[4])

    for leg in (1, 2, 3, 4):
        side = 1 if leg in (1, 3) else -1
        f0 = foot(leg)
        assert np.sign(f0[1]) == side
        moves = []
        for j in (1, 2, 3):
            pb.resetJointState(body, ids[f'j{leg}{j}'], 0.2, physicsClientId=c)
            moves.append(foot(leg) - f0)
            pb.resetJointState(body, ids[f'j{leg}{j}'], 0.0, physicsClientId=c)
        assert moves[0][0] > 0.02, f'j{leg}1'
        assert moves[1][2] > 0.02, f'j{leg}2'
        assert side * moves[2][1] < -0.02, f'j{leg}3 must bring the foot towards the body'
        claw = links[f'claw_{leg}']
        c0 = np.array(pb.getLinkState(body, claw, computeForwardKinematics=True, physicsClientId=c)[0])
        pb.resetJointState(body, ids[f'claw{leg}'], 1.0, physicsClientId=c)
        c1 = np.array(pb.getLinkState(body, claw, computeForwardKinematics=True, physicsClientId=c)[0])
        pb.resetJointState(body, ids[f'claw{leg}'], 0.0, physicsClientId=c)
        assert side * (c1 - c0)[1] > 0.003, f'claw{leg} must open outward'
