"""Kinematics of Kamanbare (ROS-free), the one forward and inverse kinematics every package uses.

* Leg kinematics: joint angles <-> foot position in the hip frame (``forward``, ``inverse``,
  ``foot_in_base``), for the controllers and the gait odometry.
* The URDF's kinematic tree (``RobotTree``): every link's transform from its parent for given joint
  positions, for the TF tree (``state_publisher``); a test checks that both give the same feet.

Geometry (the URDF's, generated from :mod:`kamanbare_description.model`; ``geometry_from_urdf``
reads it back): the hip joint jk1 turns the leg about the body normal; coxa1 (``a1``) reaches
outward to jk2, which lifts
coxa2 (``a2``, positive up); at its end jk3 swings the canela (``a3``, pointing down at 0;
positive flexes the knee, foot towards the body); the foot sphere (``foot_radius``) is at the
canela's tip. In the hip frame (x forward along the body, y outward from the body side, z along
the body normal) with q = (q1, q2, q3):

    X = a2 - a3 sin q3,   Z = -a3 cos q3                      (foot from jk2, in the leg plane)
    r = a1 + X cos q2 - Z sin q2,   z = X sin q2 + Z cos q2  (radial reach and height)
    foot = (r sin q1, r cos q1, z)

``inverse`` solves for q given a foot position: q1 = atan2(x, y), then the two-link problem for
(r - a1, z) on the knee branch with |q3| < pi/2.

The hip frame of a left leg (LEG1, LEG3) has base_link's axes; a right leg's (LEG2, LEG4) is the
mirror image (y outward = base_link -y), so the same law serves every leg (``foot_in_base``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import xml.etree.ElementTree as ET

import numpy as np

from . import model


@dataclass(frozen=True)
class LegGeometry:
    """One leg's dimensions and joint ranges; the defaults are the model's (the URDF's)."""
    a1: float = model.COXA1_LEN      # coxa1: jk1 to jk2 [m]
    a2: float = model.COXA2_LEN      # coxa2: jk2 to jk3 [m]
    a3: float = model.CANELA_LEN     # canela: jk3 to the foot centre [m]
    foot_radius: float = model.FOOT_RADIUS
    hip_x: float = model.HIP_X       # hips at (+-hip_x, +-hip_y, 0) in base_link
    hip_y: float = model.HIP_Y
    q1_limit: float = min(abs(v) for v in model.LIMITS[1])   # rad: jk1 turns within +-q1_limit
    q2_limits: tuple = tuple(model.LIMITS[2])                # rad: jk2 range
    q3_limits: tuple = tuple(model.LIMITS[3])                # rad: jk3 range
    claw_limits: tuple = tuple(model.LIMITS['claw'])          # rad: claw course, 0 = closed

    def within_limits(self, q1, q2, q3, margin: float = 0.0) -> bool:
        """True when every angle is inside its joint range by at least ``margin`` rad."""
        q1, q2, q3 = (np.asarray(v, float) for v in (q1, q2, q3))
        return bool(np.all(np.abs(q1) <= self.q1_limit - margin)
                    and np.all((q2 >= self.q2_limits[0] + margin) & (q2 <= self.q2_limits[1] - margin))
                    and np.all((q3 >= self.q3_limits[0] + margin) & (q3 <= self.q3_limits[1] - margin)))

    @property
    def stand_height(self) -> float:
        """Foot-centre depth below the hip with every joint at 0."""
        return self.a3


def forward(q1, q2, q3, g: LegGeometry = LegGeometry()):
    """Foot centre (x, y, z) in the hip frame for joint angles (arrays broadcast)."""
    X = g.a2 - g.a3 * np.sin(q3)
    Z = -g.a3 * np.cos(q3)
    r = g.a1 + X * np.cos(q2) - Z * np.sin(q2)
    z = X * np.sin(q2) + Z * np.cos(q2)
    return r * np.sin(q1), r * np.cos(q1), z


def inverse(x, y, z, g: LegGeometry = LegGeometry()):
    """Joint angles (q1, q2, q3) placing the foot centre at (x, y, z); ValueError when out of reach."""
    x, y, z = (np.asarray(v, dtype=float) for v in (x, y, z))
    q1 = np.arctan2(x, y)
    R = np.hypot(x, y) - g.a1
    D2 = R * R + z * z
    s3 = (g.a2 ** 2 + g.a3 ** 2 - D2) / (2.0 * g.a2 * g.a3)
    if np.any(np.abs(s3) > 1.0):
        raise ValueError(f'foot position out of reach: distance {np.sqrt(D2).max():.3f} m from jk2 '
                         f'(reach {abs(g.a2 - g.a3):.3f}..{g.a2 + g.a3:.3f} m)')
    q3 = np.arcsin(s3)
    q2 = np.arctan2(z, R) - np.arctan2(-g.a3 * np.cos(q3), g.a2 - g.a3 * s3)
    q2 = (q2 + math.pi) % (2.0 * math.pi) - math.pi
    return q1, q2, q3


def geometry_from_urdf(urdf_xml: str, leg: int = 1) -> LegGeometry:
    """Read a1, a2, a3 and the hip position from the joint origins of leg ``leg``, and the foot radius."""
    root = ET.fromstring(urdf_xml)
    joints = {j.get('name'): j for j in root.iter('joint')}

    def origin_x(name):
        o = joints[name].find('origin')
        return float(o.get('xyz').split()[0])

    def claw_drop(name):
        o = joints[name].find('origin')
        return -float(o.get('xyz').split()[2])

    def limits(name):
        lim = joints[name].find('limit')
        return float(lim.get('lower')), float(lim.get('upper'))

    hip = [float(v) for v in joints[f'j{leg}1'].find('origin').get('xyz').split()]
    radius = LegGeometry.foot_radius
    for link in root.iter('link'):
        if link.get('name') == f'canela_{leg}':
            for s in link.iter('sphere'):
                radius = float(s.get('radius'))
    return LegGeometry(a1=origin_x(f'j{leg}2'), a2=origin_x(f'j{leg}3'), a3=claw_drop(f'claw{leg}'),
                       foot_radius=radius, hip_x=abs(hip[0]), hip_y=abs(hip[1]),
                       q1_limit=min(abs(v) for v in limits(f'j{leg}1')), q2_limits=limits(f'j{leg}2'),
                       q3_limits=limits(f'j{leg}3'), claw_limits=limits(f'claw{leg}'))


def leg_side(leg: int) -> tuple:
    """(+1 front / -1 rear, +1 left / -1 right) of leg 1..4 (LEG1 front left ... LEG4 rear right)."""
    if leg not in model.LEG_SIDES:
        raise ValueError(f'no leg {leg}: legs are 1..4')
    return model.LEG_SIDES[leg]


def foot_in_base(leg: int, q1, q2, q3, g: LegGeometry = LegGeometry()):
    """Foot centre (x, y, z) of leg ``leg`` in base_link for its joint angles (arrays broadcast)."""
    fx, side = leg_side(leg)
    x, y, z = forward(q1, q2, q3, g)
    return fx * g.hip_x + x, side * (g.hip_y + y), z


# --- the URDF's kinematic tree ---------------------------------------------------------------------

def quat_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion (x, y, z, w) of URDF roll-pitch-yaw (fixed axes x, then y, then z)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def quat_from_axis_angle(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, float)
    n = float(np.linalg.norm(a))
    if n == 0.0:
        raise ValueError('zero joint axis')
    s = math.sin(angle / 2) / n
    return np.array([a[0] * s, a[1] * s, a[2] * s, math.cos(angle / 2)])


def quat_mul(a, b) -> np.ndarray:
    """Hamilton product a * b of quaternions (x, y, z, w): rotation b, then a."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def quat_rotate(q, v) -> np.ndarray:
    """The vector ``v`` rotated by the unit quaternion ``q`` (x, y, z, w)."""
    x, y, z, w = (float(c) for c in q)
    vx, vy, vz = (float(c) for c in v)
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)   # 2 u x v
    return np.array([vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx])


@dataclass(frozen=True)
class TreeJoint:
    name: str
    type: str             # revolute, continuous, prismatic or fixed
    parent: str
    child: str
    xyz: tuple
    rpy: tuple
    axis: tuple
    limits: tuple | None  # (lower, upper) of a revolute or prismatic joint


class RobotTree:
    """The links and joints of a URDF: each link's transform from its parent for joint positions."""

    def __init__(self, joints, root: str, name: str = ''):
        self.joints = tuple(joints)
        self.root = root
        self.name = name
        self.by_name = {j.name: j for j in self.joints}
        self.by_child = {j.child: j for j in self.joints}
        self.links = (root,) + tuple(j.child for j in self.joints)
        self.moving = tuple(j.name for j in self.joints if j.type != 'fixed')
        self.fixed = tuple(j.name for j in self.joints if j.type == 'fixed')
        self._origin_q = {j.name: quat_from_rpy(*j.rpy) for j in self.joints}

    @classmethod
    def from_urdf(cls, urdf_xml: str) -> RobotTree:
        """Parse a URDF document; ValueError with the reason when it is not a tree of known joints."""
        try:
            root = ET.fromstring(urdf_xml)
        except ET.ParseError as e:
            raise ValueError(f'URDF is not XML: {e}') from None
        if root.tag != 'robot':
            raise ValueError(f'URDF root element is <{root.tag}>, not <robot>')
        links = [lk.get('name') for lk in root.findall('link')]
        joints = []
        for j in root.findall('joint'):
            name, kind = j.get('name'), j.get('type')
            if kind not in ('revolute', 'continuous', 'prismatic', 'fixed'):
                raise ValueError(f'joint {name}: type {kind!r} is not supported')
            parent, child = j.find('parent'), j.find('child')
            if parent is None or child is None:
                raise ValueError(f'joint {name}: needs a parent and a child link')
            o = j.find('origin')
            xyz = _floats(o.get('xyz') if o is not None else None, (0.0, 0.0, 0.0), f'joint {name} origin xyz')
            rpy = _floats(o.get('rpy') if o is not None else None, (0.0, 0.0, 0.0), f'joint {name} origin rpy')
            a = j.find('axis')
            axis = _floats(a.get('xyz') if a is not None else None, (1.0, 0.0, 0.0), f'joint {name} axis')
            lim = j.find('limit')
            limits = None
            if kind in ('revolute', 'prismatic'):
                if lim is None:
                    raise ValueError(f'joint {name}: a {kind} joint needs <limit>')
                limits = (float(lim.get('lower', 0.0)), float(lim.get('upper', 0.0)))
            joints.append(TreeJoint(name, kind, parent.get('link'), child.get('link'), xyz, rpy, axis, limits))
        children = [j.child for j in joints]
        roots = [lk for lk in links if lk not in children]
        if len(roots) != 1 or len(set(children)) != len(children):
            raise ValueError(f'URDF links do not form one tree (roots: {roots})')
        unknown = {j.parent for j in joints} | set(children)
        unknown -= set(links)
        if unknown:
            raise ValueError(f'URDF joints name links that do not exist: {sorted(unknown)}')
        return cls(joints, roots[0], root.get('name', ''))

    def joint_transform(self, joint: str, position: float = 0.0):
        """(translation xyz, rotation xyzw) of the joint's child link in its parent link."""
        j = self.by_name[joint]
        t = np.asarray(j.xyz, float)
        q = self._origin_q[joint]
        if j.type in ('revolute', 'continuous'):
            q = quat_mul(q, quat_from_axis_angle(j.axis, position))
        elif j.type == 'prismatic':
            t = t + quat_rotate(q, np.asarray(j.axis, float) * position)
        return t, q

    def transforms(self, positions: dict, joints=None) -> dict:
        """joint name -> (parent, child, xyz, xyzw) for the moving joints (or ``joints``) at ``positions``
        (joint name -> value); a joint not in ``positions`` is left out."""
        out = {}
        for name in (self.moving if joints is None else joints):
            if name in positions:
                j = self.by_name[name]
                t, q = self.joint_transform(name, float(positions[name]))
                out[name] = (j.parent, j.child, t, q)
        return out

    def link_pose(self, link: str, positions: dict):
        """(xyz, xyzw) of ``link`` in the root link, every moving joint at ``positions`` (missing: 0)."""
        chain = []
        while link != self.root:
            j = self.by_child[link]
            chain.append(j)
            link = j.parent
        t, q = np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
        for j in reversed(chain):
            tj, qj = self.joint_transform(j.name, float(positions.get(j.name, 0.0)))
            t, q = t + quat_rotate(q, tj), quat_mul(q, qj)
        return t, q


def _floats(text, default, what) -> tuple:
    if text is None:
        return default
    try:
        v = tuple(float(x) for x in text.split())
    except ValueError:
        raise ValueError(f'{what}: {text!r} is not three numbers') from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ValueError(f'{what}: {text!r} is not three finite numbers')
    return v
