"""The names of kamanbare_description.names against the URDF: joints, links, chains, limits."""

import xml.etree.ElementTree as ET

import pytest

from kamanbare_description import model, urdf_text
from kamanbare_description.kinematics import LegGeometry, RobotTree, geometry_from_urdf
from kamanbare_description.names import (
    BASE_LINK,
    CHANNELS,
    CLAWS,
    FOOT_LINKS,
    GAIT_NAMES,
    HIPS,
    IMU_LINK,
    JOINTS,
    LEGS,
    LINKS,
    claw_name,
    joint_name,
    leg_links,
)


@pytest.fixture(scope='module')
def tree():
    return RobotTree.from_urdf(urdf_text())


def test_channels_are_the_urdf_moving_joints_in_board_order(tree):
    assert set(tree.moving) == set(CHANNELS) and len(CHANNELS) == 16
    assert CHANNELS[:4] == ('j11', 'j12', 'j13', 'claw1') and CHANNELS[-4:] == ('j41', 'j42', 'j43', 'claw4')
    assert set(JOINTS) | set(CLAWS) == set(CHANNELS) and HIPS == ('j11', 'j21', 'j31', 'j41')
    assert LEGS == ('LEG1', 'LEG2', 'LEG3', 'LEG4') and GAIT_NAMES == ('walk', 'trot', 'pace', 'bound')


def test_links_and_chains_are_the_urdf(tree):
    assert set(tree.links) == set(LINKS) and tree.root == BASE_LINK
    assert tree.by_child[IMU_LINK].type == 'fixed' and tree.fixed == ('imu_joint',)
    for leg in (1, 2, 3, 4):
        chain = (BASE_LINK,) + leg_links(leg)
        joints = (joint_name(leg, 1), joint_name(leg, 2), joint_name(leg, 3), claw_name(leg))
        for parent, child, joint in zip(chain, chain[1:], joints):
            j = tree.by_name[joint]
            assert (j.parent, j.child, j.type) == (parent, child, 'revolute')
    assert FOOT_LINKS == ('claw_1', 'claw_2', 'claw_3', 'claw_4')


def test_bad_names_are_refused():
    for bad in ((0, 1), (5, 1), (1, 4)):
        with pytest.raises(ValueError):
            joint_name(*bad)
    with pytest.raises(ValueError):
        claw_name(0)
    with pytest.raises(ValueError):
        leg_links(9)


def test_limits_and_geometry_match_the_urdf_for_every_leg(tree):
    root = ET.fromstring(urdf_text())
    for leg in (1, 2, 3, 4):
        assert geometry_from_urdf(urdf_text(), leg) == LegGeometry()
        for j in (1, 2, 3):
            assert tree.by_name[joint_name(leg, j)].limits == pytest.approx(model.LIMITS[j])
        assert tree.by_name[claw_name(leg)].limits == pytest.approx(model.LIMITS['claw'])
    g = LegGeometry()
    assert (g.a1, g.a2, g.a3) == (model.COXA1_LEN, model.COXA2_LEN, model.CANELA_LEN)
    assert (-g.q1_limit, g.q1_limit) == pytest.approx(model.LIMITS[1]) and g.claw_limits == model.LIMITS['claw']
    efforts = {j.get('name'): float(j.find('limit').get('effort')) for j in root.iter('joint')
               if j.find('limit') is not None}
    assert efforts['j23'] == model.EFFORT[3] and efforts['claw4'] == model.EFFORT['claw']
