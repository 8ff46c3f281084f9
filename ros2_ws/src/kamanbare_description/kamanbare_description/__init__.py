"""Kamanbare's robot description: the URDF and its generator (``model``), the names of legs, joints,
claws, links, frames and gaits (``names``), the one forward/inverse kinematics (``kinematics``), and
the state publisher node (``state_publisher``: ``robot_description``, ``/tf``, ``/tf_static``).

The URDF is installed to this package's share directory (``share/kamanbare_description/urdf/
kamanbare.urdf``) and found with the ament index, like any ROS package's resources.
"""

from __future__ import annotations

import pathlib

PACKAGE = 'kamanbare_description'
URDF_FILE = 'urdf/kamanbare.urdf'


def share_directory() -> pathlib.Path:
    """This package's installed share directory; FileNotFoundError when the ament index lacks it."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        return pathlib.Path(get_package_share_directory(PACKAGE))
    except (PackageNotFoundError, KeyError, ValueError) as e:
        raise FileNotFoundError(f'{PACKAGE} is not on the ament index ({e}): build and source the workspace '
                                '(scripts/setup, then . scripts/env.sh)') from None


def urdf_path(explicit: str = '') -> pathlib.Path:
    """The URDF to use: ``explicit`` when given, else the installed ``share/kamanbare_description/urdf``
    copy. FileNotFoundError names the missing file."""
    path = pathlib.Path(explicit) if explicit else share_directory() / URDF_FILE
    if not path.is_file():
        raise FileNotFoundError(f'URDF not found: {path}')
    return path


def urdf_text(explicit: str = '') -> str:
    """The URDF document (``urdf_path``)."""
    return urdf_path(explicit).read_text()
