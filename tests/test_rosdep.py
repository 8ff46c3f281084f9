"""Every dependency key of every package.xml is a rosdep key of the rosdistro database.

``rosdep install --from-paths ros2_ws/src --ignore-src`` resolves a key through the system
databases (``base.yaml``, ``python.yaml``: a rule for Ubuntu) or as a package of the distribution
(``jazzy/distribution.yaml``); a workspace package is skipped. The database copy is the one in
``../shared/ros2cli/rosdep/`` beside the repository; without it the test is skipped.
"""

from __future__ import annotations

import pathlib
import xml.etree.ElementTree as ET

import pytest
import yaml

pytestmark = pytest.mark.unit          # quick, and part of scripts/test --fast
ROOT = pathlib.Path(__file__).resolve().parents[1]
ROSDEP = ROOT.parent / 'shared' / 'ros2cli' / 'rosdep'
DEPEND_TAGS = ('depend', 'build_depend', 'buildtool_depend', 'build_export_depend', 'exec_depend', 'test_depend',
               'doc_depend')


def package_files() -> list:
    """The workspace's packages and the message packages it builds when the environment lacks them."""
    return sorted((ROOT / 'ros2_ws' / 'src').glob('*/package.xml')) + sorted(
        (ROOT / 'ros2_ws' / 'compat').glob('*/package.xml'))


def dependencies(path: pathlib.Path) -> list:
    root = ET.parse(path).getroot()
    return [(el.tag, el.text.strip()) for tag in DEPEND_TAGS for el in root.iter(tag)]


@pytest.fixture(scope='module')
def database():
    if not ROSDEP.is_dir():
        pytest.skip(f'no rosdep database copy at {ROSDEP} (../shared/ros2cli/rosdep beside the repository)')
    system = {}
    for name in ('base.yaml', 'python.yaml'):
        system.update(yaml.safe_load((ROSDEP / name).read_text()))
    dist = yaml.safe_load((ROSDEP / 'jazzy' / 'distribution.yaml').read_text())
    released = set()
    for repo_name, repo in dist['repositories'].items():
        release = repo.get('release')
        if release:
            released.update(release.get('packages') or [repo_name])
    return system, released


def test_every_dependency_key_resolves_with_the_rosdistro_database(database):
    system, released = database
    workspace = {ET.parse(p).getroot().findtext('name') for p in package_files()}
    assert len(workspace) == len(package_files())                     # distinct names
    assert {'kamanbare_description', 'kamanbare_interfaces', 'kamanbare_sim', 'kamanbare_actuators',
            'kamanbare_general_control', 'kamanbare_mission', 'kamanbare_bringup', 'kamanbare_tuning',
            'kamanbare_bag', 'kamanbare_evaluation', 'kamanbare_testing', 'tf2_msgs'} <= workspace
    bad = []
    for path in package_files():
        for tag, key in dependencies(path):
            if key in workspace or key in released:
                continue
            rule = system.get(key)
            if rule is None:
                bad.append(f'{path.parent.name}: <{tag}>{key}: no such rosdep key')
            elif not isinstance(rule, dict) or 'ubuntu' not in rule:
                bad.append(f'{path.parent.name}: <{tag}>{key}: no rule for Ubuntu')
    assert not bad, '\n'.join(bad)


def test_the_database_check_tells_a_missing_key(database):
    system, released = database
    assert 'python3-pybullet' not in system and 'python3-zstandard' not in system
    assert 'python3-pybullet-pip' in system and 'rclpy' in released and 'launch_ros' in released
