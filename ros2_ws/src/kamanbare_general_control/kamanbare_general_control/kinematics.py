"""Leg kinematics of Kamanbare (ROS-free): joint angles <-> foot position in the hip frame.

Geometry (the URDF's, ``urdf/kamanbare.urdf``; ``geometry_from_urdf`` reads it back): the hip
joint jk1 turns the leg about the body normal; coxa1 (``a1``) reaches outward to jk2, which lifts
coxa2 (``a2``, positive up); at its end jk3 swings the canela (``a3``, pointing down at 0;
positive flexes the knee, foot towards the body); the foot sphere (``foot_radius``) is at the
canela's tip. In the hip frame (x forward along the body, y outward from the body side, z along
the body normal) with q = (q1, q2, q3):

    X = a2 - a3 sin q3,   Z = -a3 cos q3                      (foot from jk2, in the leg plane)
    r = a1 + X cos q2 - Z sin q2,   z = X sin q2 + Z cos q2  (radial reach and height)
    foot = (r sin q1, r cos q1, z)

``inverse`` solves for q given a foot position: q1 = atan2(x, y), then the two-link problem for
(r - a1, z) on the knee branch with |q3| < pi/2.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import xml.etree.ElementTree as ET

import numpy as np


@dataclass(frozen=True)
class LegGeometry:
    a1: float = 0.04    # coxa1: jk1 to jk2 [m]
    a2: float = 0.10    # coxa2: jk2 to jk3 [m]
    a3: float = 0.12    # canela: jk3 to the foot centre [m]
    foot_radius: float = 0.012
    hip_x: float = 0.11  # hips at (+-hip_x, +-hip_y, 0) in base_link
    hip_y: float = 0.08
    q1_limit: float = 0.8            # rad: jk1 turns within +-q1_limit
    q2_limits: tuple = (-1.2, 1.2)   # rad: jk2 range
    q3_limits: tuple = (-0.8, 1.4)   # rad: jk3 range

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
                       q3_limits=limits(f'j{leg}3'))
