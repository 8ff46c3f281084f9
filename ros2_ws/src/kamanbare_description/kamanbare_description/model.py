"""The robot model: the project's own assumed dimensions and masses, and the URDF generator.

The paper gives no dimensions, masses or motor data; every number here is this project's
assumption for a tree-climbing quadruped of about 2.6 kg. This module is the one place they are
written: ``urdf/kamanbare.urdf`` of this package is the output of
``python -m kamanbare_description.model > ros2_ws/src/kamanbare_description/urdf/kamanbare.urdf``
(a test checks that the committed file matches), and :mod:`kamanbare_description.kinematics` takes
its leg geometry and limits from here.

Frames: ``base_link`` (REP 105: x forward, y left, z up, the normal of the body's belly plane)
at the centre of the body box. Each leg's chain starts at a hip on a side of the body; the hip
joint frame is yawed so that its local x points outward (left legs +y, right legs -y) and z
is the body normal. With all joints at 0 the leg stands: coxa1 and coxa2 horizontal and
outward, canela (shin) pointing straight down, claw closed.

Joint axes, chosen so the sign conventions of ``kamanbare_description.names`` hold
for every leg: jk1 about -z (left) / +z (right) -> positive moves the foot forward (+x);
jk2 about local -y -> positive lifts the foot; jk3 about local +y -> positive swings the foot
towards the body (knee flexion); clawk about local -y -> positive opens the claw.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import sys

from .names import LEGS as LEG_NAMES

# leg -> (hip x, hip side: +1 left, -1 right)
LEG_SIDES = {1: (+1, +1), 2: (+1, -1), 3: (-1, +1), 4: (-1, -1)}


@dataclass(frozen=True)
class Box:
    x: float
    y: float
    z: float


# --- dimensions [m] and masses [kg] (project assumptions) ------------------------------------
BODY = Box(0.28, 0.16, 0.06)
BODY_MASS = 1.295         # frame, TS-7250 main board, 4 motor boards, battery
IMU_MASS = 0.005          # the IMU board (a link needs a mass in PyBullet)
HIP_X = 0.11              # hips at (+-HIP_X, +-HIP_Y, 0) in base_link
HIP_Y = 0.08
COXA1_LEN, COXA1_MASS = 0.04, 0.10      # carries the jk2 motor
COXA2_LEN, COXA2_MASS = 0.10, 0.12      # carries the jk3 motor
CANELA_LEN, CANELA_MASS = 0.12, 0.08    # carries the claw motor
CLAW_MASS = 0.03
FOOT_RADIUS = 0.012                     # collision sphere at the canela tip (the foot pad)
# The claw finger pivots at the foot centre (the claw joint) and its tip is a collision sphere at
# CLAW_TIP_DIST from the pivot: at claw angle q the tip centre points CLAW_TIP_ANGLE + q from the
# canela's -z outwards (+x). Closing (q falling) sweeps the tip down and inwards into the surface
# under the foot, where bark catches it; fully closed it stands out CLAW_PROTRUSION beyond the pad
# (on hard ground the robot stands on its claw tips), open (q >= 0.8) it is drawn in 3 mm behind it.
CLAW_TIP_ANGLE = 0.2                    # rad
CLAW_TIP_DIST = 0.0125                  # m
CLAW_TIP_RADIUS = 0.002                 # m
CLAW_PROTRUSION = CLAW_TIP_DIST * math.cos(CLAW_TIP_ANGLE) + CLAW_TIP_RADIUS - FOOT_RADIUS   # 2.25 mm

# joint limits [rad] = the course between the two micro switches
LIMITS = {
    1: (-0.8, 0.8),    # jk1 hip protraction (+) / retraction (-)
    2: (-1.2, 1.2),    # jk2 elevation: lift (+) / press down (-), far enough to hug a thin trunk
    3: (-0.8, 1.4),    # jk3 knee: flex (+) / extend (-)
    'claw': (0.0, 1.2),  # claw: closed (0) / open (+)
}
EFFORT = {1: 2.0, 2: 2.0, 3: 2.0, 'claw': 1.0}      # N m, about the motors' stall torque
VELOCITY = {1: 8.0, 2: 8.0, 3: 8.0, 'claw': 8.0}    # rad/s, above the no-load speed


def total_mass() -> float:
    return BODY_MASS + IMU_MASS + 4 * (COXA1_MASS + COXA2_MASS + CANELA_MASS + CLAW_MASS)


def box_inertia(m: float, b: Box) -> tuple:
    return (m * (b.y ** 2 + b.z ** 2) / 12, m * (b.x ** 2 + b.z ** 2) / 12, m * (b.x ** 2 + b.y ** 2) / 12)


def standing_height() -> float:
    """Height of base_link above flat ground with every joint at 0 (the closed claws' tips touching)."""
    return pad_height() + max(0.0, CLAW_PROTRUSION)


def pad_height() -> float:
    """Height of base_link above flat ground with every joint at 0 but the claws open (pads touching)."""
    return CANELA_LEN + FOOT_RADIUS


def _f(*v) -> str:
    return ' '.join(f'{x:.6g}' for x in v)


def _inertial(m: float, b: Box, xyz) -> str:
    ixx, iyy, izz = box_inertia(m, b)
    return (f'    <inertial><origin xyz="{_f(*xyz)}"/><mass value="{m:.6g}"/>'
            f'<inertia ixx="{ixx:.6g}" iyy="{iyy:.6g}" izz="{izz:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>\n')


def _box_link(name: str, m: float, b: Box, xyz, color: str, collide: bool = True, extra: str = '') -> str:
    geo = f'<geometry><box size="{_f(b.x, b.y, b.z)}"/></geometry>'
    out = f'  <link name="{name}">\n' + _inertial(m, b, xyz)
    out += f'    <visual><origin xyz="{_f(*xyz)}"/>{geo}<material name="{color}"/></visual>\n'
    if collide:
        out += f'    <collision><origin xyz="{_f(*xyz)}"/>{geo}</collision>\n'
    return out + extra + '  </link>\n'


def _joint(name: str, parent: str, child: str, xyz, rpy, axis, key) -> str:
    lo, hi = LIMITS[key]
    return (f'  <joint name="{name}" type="revolute">\n'
            f'    <parent link="{parent}"/><child link="{child}"/>\n'
            f'    <origin xyz="{_f(*xyz)}" rpy="{_f(*rpy)}"/><axis xyz="{_f(*axis)}"/>\n'
            f'    <limit lower="{lo:.6g}" upper="{hi:.6g}" effort="{EFFORT[key]:.6g}"'
            f' velocity="{VELOCITY[key]:.6g}"/>\n'
            f'  </joint>\n')


def claw_tip(q: float = 0.0) -> tuple:
    """Claw tip centre (x, z) in the canela frame (origin at the foot centre) at claw angle ``q``."""
    a = CLAW_TIP_ANGLE + q
    return (CLAW_TIP_DIST * math.sin(a), -CLAW_TIP_DIST * math.cos(a))


def _claw_link(name: str) -> str:
    """The claw finger: a box from the pivot to the tip (inertia, visual) and a collision sphere at its tip."""
    a = CLAW_TIP_ANGLE
    length = CLAW_TIP_DIST + CLAW_TIP_RADIUS
    finger = Box(0.004, 0.01, length)
    mid = (length / 2 * math.sin(a), 0.0, -length / 2 * math.cos(a))
    tip = (CLAW_TIP_DIST * math.sin(a), 0.0, -CLAW_TIP_DIST * math.cos(a))
    ixx, iyy, izz = box_inertia(CLAW_MASS, finger)
    geo = f'<geometry><box size="{_f(finger.x, finger.y, finger.z)}"/></geometry>'
    return (f'  <link name="{name}">\n'
            f'    <inertial><origin xyz="{_f(*mid)}" rpy="{_f(0, -a, 0)}"/><mass value="{CLAW_MASS:.6g}"/>'
            f'<inertia ixx="{ixx:.6g}" iyy="{iyy:.6g}" izz="{izz:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>\n'
            f'    <visual><origin xyz="{_f(*mid)}" rpy="{_f(0, -a, 0)}"/>{geo}<material name="claw"/></visual>\n'
            f'    <collision><origin xyz="{_f(*tip)}"/>'
            f'<geometry><sphere radius="{CLAW_TIP_RADIUS:.6g}"/></geometry></collision>\n'
            '  </link>\n')


def urdf_xml() -> str:
    out = ['<?xml version="1.0"?>\n',
           '<!-- Generated by "python -m kamanbare_description.model"\n'
           '     (ros2_ws/src/kamanbare_description/kamanbare_description/model.py):\n'
           '     edit the generator, not this file. Dimensions, masses and limits are the project\'s own\n'
           f'     assumptions (the paper gives none). Total mass {total_mass():.3f} kg. -->\n',
           '<robot name="kamanbare">\n',
           '  <material name="body"><color rgba="0.25 0.35 0.25 1"/></material>\n',
           '  <material name="leg"><color rgba="0.7 0.7 0.65 1"/></material>\n',
           '  <material name="claw"><color rgba="0.6 0.3 0.1 1"/></material>\n']
    out.append(_box_link('base_link', BODY_MASS, BODY, (0, 0, 0), 'body'))
    out.append('  <link name="imu_link">\n' + _inertial(IMU_MASS, Box(0.02, 0.02, 0.005), (0, 0, 0)) + '  </link>\n')
    out.append('  <joint name="imu_joint" type="fixed"><parent link="base_link"/><child link="imu_link"/>'
               '<origin xyz="0 0 0.01"/></joint>\n')
    for leg in (1, 2, 3, 4):
        sx, side = LEG_SIDES[leg]
        yaw = side * math.pi / 2
        c1, c2, ca, cl = (f'{p}{leg}' for p in ('coxa1_', 'coxa2_', 'canela_', 'claw_'))
        out.append(f'  <!-- {LEG_NAMES[leg - 1]}: {"front" if sx > 0 else "rear"} {"left" if side > 0 else "right"}'
                   f' -->\n')
        out.append(_joint(f'j{leg}1', 'base_link', c1, (sx * HIP_X, side * HIP_Y, 0), (0, 0, yaw),
                          (0, 0, -side), 1))
        out.append(_box_link(c1, COXA1_MASS, Box(COXA1_LEN, 0.035, 0.035), (COXA1_LEN / 2, 0, 0), 'leg',
                             collide=False))
        out.append(_joint(f'j{leg}2', c1, c2, (COXA1_LEN, 0, 0), (0, 0, 0), (0, -1, 0), 2))
        out.append(_box_link(c2, COXA2_MASS, Box(COXA2_LEN, 0.025, 0.02), (COXA2_LEN / 2, 0, 0), 'leg'))
        out.append(_joint(f'j{leg}3', c2, ca, (COXA2_LEN, 0, 0), (0, 0, 0), (0, 1, 0), 3))
        foot = (f'    <collision><origin xyz="{_f(0, 0, -CANELA_LEN)}"/>'
                f'<geometry><sphere radius="{FOOT_RADIUS:.6g}"/></geometry></collision>\n')
        out.append(_box_link(ca, CANELA_MASS, Box(0.018, 0.018, CANELA_LEN), (0, 0, -CANELA_LEN / 2), 'leg',
                             extra=foot))
        out.append(_joint(f'claw{leg}', ca, cl, (0, 0, -CANELA_LEN), (0, 0, 0), (0, -1, 0), 'claw'))
        out.append(_claw_link(cl))
    out.append('</robot>\n')
    return ''.join(out)


if __name__ == '__main__':
    sys.stdout.write(urdf_xml())
