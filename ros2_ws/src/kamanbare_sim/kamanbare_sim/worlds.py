"""Worlds (PyBullet): flat ground, a slope of any angle, a vertical bark wall, a tree trunk.

Every world has a ground plane at z = 0 (the robot falls onto it when it loses its grip).

* ``flat``:  the robot stands on the ground.
* ``slope``: a plane through the origin tilted by ``slope_angle`` degrees about y, uphill towards
  +x (0 = flat, 90 = vertical, negative = downhill); the robot stands on it facing uphill.
* ``wall``:  a vertical bark wall, face at x = 0, normal +x; the robot's belly on the wall, head
  up (+z), base at ``start_height``.
* ``tree``:  a vertical trunk (cylinder, radius ``tree_radius``, 20 m tall) on the z axis; the
  robot on its +x side, head up, base at ``start_height``.

``start_on_ground`` (wall, tree, a rising slope): the robot instead stands on the ground in front
of the surface, level, facing it, ``start_distance`` from its body's front face to the wall's
face, the trunk's nearest line or the slope's foot line; the ground extends in front of each.

Bark (wall, trunk, and a slope with ``slope_bark``) is grippable by the claws; the ground and a
plain slope are not. ``ground_friction``
and ``bark_friction`` are the lateral friction coefficients (the feet use the same).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np
import pybullet as pb

from kamanbare_description.model import BODY

WORLDS = ('flat', 'slope', 'wall', 'tree')


@dataclass(frozen=True)
class WorldParams:
    name: str = 'flat'
    slope_angle: float = 0.0       # deg
    tree_radius: float = 0.25      # m
    start_height: float = 0.5      # m (wall, tree)
    ground_friction: float = 0.8
    bark_friction: float = 1.0
    slope_bark: bool = False       # slope: covered in bark (a leaning trunk face), so claws can grip it
    missing_fraction: float = 0.0  # wall, tree: fraction of bark patches a claw cannot grip
    patch_size: float = 0.03       # m, side of a bark patch
    patch_seed: int = 0            # which patches are missing
    start_on_ground: bool = False  # wall, tree, slope: start standing on the ground in front of the surface
    start_distance: float = 0.10   # m: start_on_ground: gap from the body's front face to the surface


def patch_missing(params: WorldParams, point) -> bool:
    """True when the bark patch under ``point`` (world frame) cannot be gripped.

    The bark surface is cut into square patches of ``patch_size`` in its own coordinates (wall:
    y and z; trunk: arc length around the axis and z). Each patch is missing with probability
    ``missing_fraction``, decided by a hash of its indices and ``patch_seed``: the same patches for
    the same seed, whatever the order in which the robot visits them.
    """
    if params.missing_fraction <= 0.0:
        return False
    x, y, z = (float(v) for v in point)
    if params.name == 'tree':
        u = math.atan2(y, x) * params.tree_radius
    else:
        u = y
    i, j = math.floor(u / params.patch_size), math.floor(z / params.patch_size)
    rng = np.random.default_rng([params.patch_seed & 0x7FFFFFFF, i & 0xFFFFFFFF, j & 0xFFFFFFFF])
    return bool(rng.random() < params.missing_fraction)


@dataclass
class World:
    params: WorldParams
    ground: int
    surface: int                  # the body the robot starts on
    grippable: list = field(default_factory=list)
    base_pos: tuple = (0.0, 0.0, 0.0)
    base_orn: tuple = (0.0, 0.0, 0.0, 1.0)
    normal: tuple = (0.0, 0.0, 1.0)   # surface normal at the start, world frame


def _quat_from_matrix(r) -> tuple:
    r = np.asarray(r, float)
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return (x, y, z, w)


def validate(params: WorldParams) -> None:
    if params.name not in WORLDS:
        raise ValueError(f"unknown world '{params.name}': choose one of {', '.join(WORLDS)}")
    if not -90.0 <= params.slope_angle <= 90.0:
        raise ValueError(f'slope_angle {params.slope_angle} deg outside -90..90')
    if not 0.03 <= params.tree_radius <= 5.0:
        raise ValueError(f'tree_radius {params.tree_radius} m outside 0.03..5')
    if params.ground_friction < 0 or params.bark_friction < 0:
        raise ValueError('friction coefficients must be >= 0')
    if not 0.0 <= params.missing_fraction <= 1.0:
        raise ValueError(f'missing_fraction {params.missing_fraction} outside 0..1')
    if not params.patch_size > 0.0:
        raise ValueError(f'patch_size must be > 0 m, got {params.patch_size}')
    if not (math.isfinite(params.start_distance) and 0.0 <= params.start_distance <= 10.0):
        raise ValueError(f'start_distance {params.start_distance} m outside 0..10')
    if params.start_on_ground and params.name == 'slope' and params.slope_angle <= 0.0:
        raise ValueError('start_on_ground on a slope needs it to rise (slope_angle > 0): a falling slope '
                         'has no ground in front of it')


# with every joint at 0 the body box is the robot's foremost part: its front face is BODY_FRONT ahead
# of the base, the front feet's centres 0.03 m behind that face (hips at +-0.11 m, legs straight out)
BODY_FRONT = BODY.x / 2      # 0.14 m


def _on_ground(params: WorldParams, face_x: float, h0: float) -> tuple:
    """Base pose standing on the ground, level, facing -x towards a surface whose face is at x = face_x."""
    return (face_x + params.start_distance + BODY_FRONT, 0.0, h0), (0.0, 0.0, 1.0, 0.0)


def build(client: int, params: WorldParams, standing_height: float, pad_height: float | None = None) -> World:
    """Create the world's bodies in the PyBullet ``client``; returns where to put the robot.

    ``standing_height``: base above the ground standing in the zero pose (claws closed); ``pad_height``
    the same with the claws open, for a start on a wall, trunk or slope (default: ``standing_height``)."""
    validate(params)
    hp = (standing_height if pad_height is None else pad_height) + 0.002
    plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client)
    ground = pb.createMultiBody(0, plane, physicsClientId=client)
    pb.changeDynamics(ground, -1, lateralFriction=params.ground_friction, physicsClientId=client)
    h0 = standing_height + 0.002
    head_up = np.array([[0, 0, 1], [0, -1, 0], [1, 0, 0]], float)  # base x = world z, base z = world x
    if params.name == 'flat':
        return World(params, ground, ground, [], (0, 0, h0), (0, 0, 0, 1), (0, 0, 1))
    if params.name == 'slope':
        a = math.radians(params.slope_angle)
        orn = pb.getQuaternionFromEuler((0, -a, 0))
        slope = pb.createMultiBody(0, plane, basePosition=(0, 0, 0), baseOrientation=orn, physicsClientId=client)
        friction = params.bark_friction if params.slope_bark else params.ground_friction
        pb.changeDynamics(slope, -1, lateralFriction=friction, physicsClientId=client)
        normal = (-math.sin(a), 0.0, math.cos(a))
        if params.start_on_ground:   # on the ground below the slope's foot (x < 0), facing uphill (+x)
            pos = (-(params.start_distance + BODY_FRONT), 0.0, h0)
            return World(params, ground, ground, [slope] if params.slope_bark else [], pos, (0, 0, 0, 1), (0, 0, 1))
        # 0.4 m up the slope (down it when the angle is negative), clear of the ground plane
        s_up = 0.4 if a >= 0 else -0.4
        pos = tuple(s_up * u + hp * n for u, n in zip((math.cos(a), 0.0, math.sin(a)), normal))
        return World(params, ground, slope, [slope] if params.slope_bark else [], pos, orn, normal)
    if params.name == 'wall':
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=(0.05, 3.0, 10.0), physicsClientId=client)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=(0.05, 3.0, 10.0), rgbaColor=(0.45, 0.3, 0.2, 1),
                                   physicsClientId=client)
        wall = pb.createMultiBody(0, shape, vis, basePosition=(-0.05, 0, 10.0), physicsClientId=client)
        pb.changeDynamics(wall, -1, lateralFriction=params.bark_friction, physicsClientId=client)
        if params.start_on_ground:
            return World(params, ground, ground, [wall], *_on_ground(params, 0.0, h0), (0, 0, 1))
        return World(params, ground, wall, [wall], (hp, 0, params.start_height), _quat_from_matrix(head_up),
                     (1, 0, 0))
    r = params.tree_radius
    shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=20.0, physicsClientId=client)
    vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=20.0, rgbaColor=(0.45, 0.3, 0.2, 1),
                               physicsClientId=client)
    trunk = pb.createMultiBody(0, shape, vis, basePosition=(0, 0, 10.0), physicsClientId=client)
    pb.changeDynamics(trunk, -1, lateralFriction=params.bark_friction, physicsClientId=client)
    if params.start_on_ground:
        return World(params, ground, ground, [trunk], *_on_ground(params, r, h0), (0, 0, 1))
    return World(params, ground, trunk, [trunk], (r + hp, 0, params.start_height), _quat_from_matrix(head_up),
                 (1, 0, 0))
