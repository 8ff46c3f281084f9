"""Climbing: the foot-path leg mapping, rigid-body stance motion and the claw coordination (ROS-free).

Foot path (``leg_mapping: foot``)
---------------------------------
On bark every stance foot is pinned by its claw, so the body can only move if all stance feet
move as one rigid body seen from the body frame. The paper's mapping (hip = H, a smooth
oscillation that differs from leg to leg) makes gripped feet pull against each other: in the sim
all four claws slip within half a second of the first step. The foot mapping keeps the CPG as the
rhythm and the phase source and moves every stance foot with one rigid-body motion of the body.

Body motion: a twist (v, w) in ``base_link`` (x forward, y left, z the body normal, REP 103): v the
linear velocity of the body origin, w the angular velocity. A world-fixed stance foot at p (body
frame) moves in the body frame by ``M(ds)^-1 p``, M the screw displacement of the twist over ds
seconds of CPG time (exact, not linearised). From a velocity command (linear.x, angular.z):

* flat surface (wall, slope, ground): v = (vx, 0, 0), w = (0, 0, wz): the robot turns about the
  surface normal;
* trunk (``surface_radius`` R > 0): angular.z moves the robot around the trunk: a rotation about
  the trunk axis (parallel to body x, ``R + depth + foot_radius`` below the body origin) at rate wz,
  so that combined with vx the path is a helix around the trunk; positive wz goes to the robot's
  left.

Leg phase (CPG time): the CPG integrates in its own time; Tr and Ta scaled together by s only slow
the same orbit down, so the network's *base time* sigma (CPG time divided by s) runs the same
limit cycle at any speed. psi_k = (sigma - sigma_up_k) / T_base modulo 1, sigma_up_k the last upward
zero crossing of H_k in base time and T_base the base period: continuous across speed changes,
and frozen while the CPG is held (a hold or a stand never changes the gait's timing). The swing is
the ``1 - duty_factor`` part of the cycle centred on that crossing.

Swing: from the lift-off point to the touchdown target ``M(T_stance / 2) n_k``, n_k the leg's
neutral point (``lateral`` outward from the hip, at the depth of its last stance) carried half a
stance ahead by the body's motion, plus any support-search offset; along
``u - sin(2 pi u) / (2 pi)`` with a ``lift * sin(pi u)`` rise, on its own clock.

Claw coordination (``surface: bark``)
-------------------------------------
Each leg is in one of: STANCE (claw closed), SWING (claw open), REACH (the swing is over: the foot,
claw still open, goes on into the surface at ``reach_speed`` until it is blocked by it, as the leg's
own joint sensors show, or ``reach_depth`` further), TOUCHDOWN (claw closing, waiting for the grip),
RETRY (reopened to reach for a support point again), FAILED.

The safety invariant, enforced in ``ClawCoordinator._may_open`` only: a claw is opened only when
at least ``min_grips`` *other* claws grip, by the coordinator's own sensor judgement, and a leg
commanded to open counts as not gripping from that instant (its grip flag is cleared in the same
call). With four legs and ``min_grips`` 3 at most one claw is ever off the bark.

A claw grips when it is commanded closed, its angle stays above ``grip_detect`` rad, within
``grip_still`` rad of where it stopped, for ``settle_time``, with its lower end switch open. A
gripping claw that closes further than ``slip_angle`` below the angle it gripped at, or trips its
switch, has let go (a slip): detected within a few control periods (the claw motor closes an
empty claw at several rad/s), counted, reported and regripped where it is.

The CPG is held (base time stops, every leg waits) while a leg is due to lift off but fewer than
``min_grips`` other claws grip, while a touchdown claw has neither gripped nor tripped, and while a
leg retries. A hold longer than ``stall_time`` while the robot is commanded to move is a stall: it
is reported once with its reason (``stall`` in the status) until the gait moves again.

Support-point search: a touchdown claw that closes fully (switch tripped: no support point) or
times out reopens and reaches again with the next offset of ``SEARCH_PATTERN`` (further along the
motion, outward, inward, deeper, diagonals, back), in units of ``search_step`` (default 0.03 m,
one bark patch) and ``search_depth``; offsets the leg cannot reach are skipped. After
``max_tries`` failed tries the robot stops: every claw closed, the CPG held, and a report that
names the leg and says how many claws still grip.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import math

import numpy as np

from kamanbare_description.kinematics import LegGeometry, inverse

LEG_X = np.array([1.0, 1.0, -1.0, -1.0])      # LEG1 FL, LEG2 FR, LEG3 RL, LEG4 RR: front (+1) or rear
LEG_SIDE = np.array([1.0, -1.0, 1.0, -1.0])   # left (+1) or right (-1)

# support search: (along the motion, outward, deeper) in units of search_step, search_step, search_depth
SEARCH_PATTERN = ((1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (1, 1, 0), (1, -1, 0), (-1, 0, 0),
                  (2, 0, 0), (1, 0, 1), (-1, 1, 0), (-1, -1, 0))
DEEPER_FIRST = ((0, 0, 1), (0, 0, 2)) + tuple(t for t in SEARCH_PATTERN if t != (0, 0, 1))


class LegState(enum.IntEnum):
    STANCE = 0
    SWING = 1
    TOUCHDOWN = 2
    RETRY = 3
    FAILED = 4
    REACH = 5


@dataclass
class FootPathParams:
    stride: float = 0.08       # m: stance stride the gait period is chosen for
    max_stride: float = 0.10   # m: the longest stance stride (leg reach); faster commands are capped
    lateral: float = 0.14      # m, foot centre outward from the hip (the URDF's zero pose)
    depth: float = 0.12        # m, stance foot centre below the hip (the URDF's zero pose)
    lift: float = 0.035        # m, swing lift at mid-swing
    press: float = -0.005      # m: a swing aims this far into the surface (negative: short of it; a reach finds it)
    standoff_rate: float = 0.01  # m/s: how fast the supporting feet restore the body's standoff
    attitude_rate: float = 0.1  # rad/s: how fast they turn the body back parallel to the surface
    joint_margin: float = 0.1   # rad: foot targets keep every joint this far inside its range
    max_foot_tilt: float = 0.55  # rad: on a trunk, feet step out no further than where the bark slopes this much
    strain_relief: float = 0.5  # s: time constant with which gripped feet's references give way to strain
    hug: float = 0.08          # m: body origin this far above the surface at its centre line; 0: as started
    duty_factor: float = 0.85  # fraction of a cycle in stance
    surface_radius: float = 0.0  # m: 0 = flat surface (wall, slope, ground); > 0 a trunk of this radius
    min_period: float = 1.0    # s: shortest gait period (the claws need time to close and confirm)
    max_period: float = 6.0    # s: longest gait period (slow commands shorten the stride instead)

    def validate(self):
        for name in ('stride', 'max_stride', 'lateral', 'depth', 'lift', 'min_period', 'max_period'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f'{name} must be a finite value >= 0, got {v}')
        if not 0.5 <= self.duty_factor < 1.0:
            raise ValueError(f'duty_factor must be in [0.5, 1), got {self.duty_factor}')
        if not (math.isfinite(self.surface_radius) and self.surface_radius >= 0.0):
            raise ValueError(f'surface_radius must be >= 0 m (0: flat), got {self.surface_radius}')
        if not 0.0 < self.min_period <= self.max_period:
            raise ValueError(f'need 0 < min_period <= max_period, got {self.min_period}, {self.max_period}')


@dataclass
class ClawParams:
    min_grips: int = 3          # other claws that must grip before a claw opens
    claw_open: float = 0.8      # rad
    grip_detect: float = 0.1    # rad: a gripping claw stops on the bark above this angle
    grip_speed: float = 2.0     # rad/s: faster than this the claw is still closing
    grip_still: float = 0.03    # rad: how far a gripping claw may wander (noise) while settling
    settle_time: float = 0.06   # s the claw must look gripped before the grip counts
    slip_angle: float = 0.06    # rad: a gripping claw closing this far past its grip angle let go
    close_timeout: float = 1.0  # s to wait for a closing claw to grip or trip
    reopen_time: float = 0.25   # s a retrying claw stays open
    search_step: float = 0.03   # m: support search offset (one bark patch)
    search_depth: float = 0.008  # m: support search, reaching deeper into the surface
    max_tries: int = 6          # search tries before the robot stops and reports
    stall_time: float = 3.0     # s: a longer hold while commanded to move is reported as a stall
    reach_speed: float = 0.03   # m/s: a landed foot goes on into the surface this fast until it is blocked
    probe_speed: float = 0.01   # m/s: the same within probe_height of the fitted surface (the controller's)
    reach_depth: float = 0.012  # m: the furthest it goes on before the claw closes all the same (a trunk, whose
    # surface curves away from the feet, needs more)
    contact_frames: int = 3     # successive sensor frames a foot must be blocked to count as on the surface
    reach_settle: float = 0.06  # s a landed foot holds still before it is judged (the swing's lag dies out)

    def validate(self):
        if not 0 <= self.min_grips <= 3:
            raise ValueError(f'min_grips must be 0..3, got {self.min_grips}')
        if not 1 <= self.max_tries <= len(SEARCH_PATTERN):
            raise ValueError(f'max_tries must be 1..{len(SEARCH_PATTERN)} (the search pattern), got {self.max_tries}')
        for name in ('claw_open', 'grip_detect', 'grip_speed', 'grip_still', 'settle_time', 'slip_angle',
                     'close_timeout', 'reopen_time', 'search_step', 'search_depth', 'stall_time', 'reach_speed',
                     'reach_depth', 'reach_settle'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f'{name} must be a finite value >= 0, got {v}')


# --- rigid-body motion -------------------------------------------------------------------------
def _rotation(axis_angle) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    a = np.asarray(axis_angle, float)
    th = float(np.linalg.norm(a))
    if th < 1e-12:
        return np.eye(3)
    k = a / th
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * (K @ K)


def screw(v, w, s: float):
    """Body displacement after moving with twist (v, w) for s seconds: (R, c, d) such that a point
    fixed to the body at p (old body frame) is then at ``R (p - c) + c + d`` (old body frame)."""
    v, w = np.asarray(v, float), np.asarray(w, float)
    w2 = float(w @ w)
    if w2 < 1e-18:
        return np.eye(3), np.zeros(3), v * s
    c = np.cross(w, v) / w2
    d = (w @ v) / w2 * w * s
    return _rotation(w * s), c, d


def move_body(p, v, w, s):
    """Where body-fixed points p (..., 3) are after the body moved with (v, w) for s [old body frame]."""
    R, c, d = screw(v, w, s)
    return (np.asarray(p, float) - c) @ R.T + c + d


def move_world_point(p, v, w, s):
    """Body-frame coordinates of world-fixed points p (..., 3) after the body moved with (v, w) for s."""
    R, c, d = screw(v, w, s)
    return (np.asarray(p, float) - c - d) @ R + c


def hip_to_body(feet_hip, g: LegGeometry) -> np.ndarray:
    """(4, 3) foot positions from the hip frames (x forward, y outward, z normal) to base_link."""
    f = np.asarray(feet_hip, float)
    return np.column_stack([LEG_X * g.hip_x + f[:, 0], LEG_SIDE * (g.hip_y + f[:, 1]), f[:, 2]])


def body_to_hip(feet_body, g: LegGeometry) -> np.ndarray:
    f = np.asarray(feet_body, float)
    return np.column_stack([f[:, 0] - LEG_X * g.hip_x, LEG_SIDE * f[:, 1] - g.hip_y, f[:, 2]])


def command_twist(vx: float, wz: float, p: FootPathParams, g: LegGeometry):
    """Body twist (v, w) for a velocity command on the surface (see the module docstring)."""
    if p.surface_radius > 0.0:
        zc = p.surface_radius + (p.hug or p.depth) + g.foot_radius      # trunk axis below the body origin
        return np.array([vx, wz * zc, 0.0]), np.array([-wz, 0.0, 0.0])
    return np.array([vx, 0.0, 0.0]), np.array([0.0, 0.0, wz])


def foot_speed(v, w, points) -> float:
    """Fastest speed at which the body moves over any of the body-frame points [m/s]."""
    pts = np.asarray(points, float)
    return float(np.max(np.linalg.norm(np.asarray(v, float) + np.cross(w, pts), axis=1)))


def surface_offsets(measured_body, neutral_body, support, limit: float = 0.03) -> np.ndarray:
    """How far the surface lies off each leg's neutral depth (body frame z; negative: deeper).

    The claws that grip hold their feet on the surface, so the measured gripped feet show where it
    is: their depth minus their neutral depth, fitted by a plane ``e = a + b x + c y`` through them
    (the body's standoff, pitch and roll against the surface), evaluated at every leg's neutral
    point. With fewer than three gripping feet the surface is taken as it was (0)."""
    idx = [j for j in range(4) if support[j]]
    if len(idx) < 3:
        return np.zeros(4)
    m, n = np.asarray(measured_body, float), np.asarray(neutral_body, float)
    A = np.column_stack([np.ones(len(idx)), n[idx, 0], n[idx, 1]])
    coef, *_ = np.linalg.lstsq(A, m[idx, 2] - n[idx, 2], rcond=None)
    return np.clip(coef[0] + coef[1] * n[:, 0] + coef[2] * n[:, 1], -limit, limit)


def surface_plane(measured_body, support):
    """The surface under the feet, from the gripped ones: the plane ``z = a + b x + c y`` (body frame)
    through the measured foot centres of the claws that grip (pinned on the bark, so they lie on it).
    None with fewer than three. On a trunk whose axis runs along the body, a foot target beside a
    gripped foot of the same side lies on this plane too (the surface's depth depends on y only)."""
    idx = [j for j in range(4) if support[j]]
    if len(idx) < 3:
        return None
    m = np.asarray(measured_body, float)[idx]
    A = np.column_stack([np.ones(len(idx)), m[:, 0], m[:, 1]])
    coef, *_ = np.linalg.lstsq(A, m[:, 2], rcond=None)
    return coef


def fit_surface(measured_body, support, radius: float = 0.0):
    """The surface under the feet as a function ``depth(x, y)`` (body frame, foot-centre height), fitted
    to the measured centres of the gripped feet; None with fewer than three.

    Flat (``radius`` 0): the plane through them (``surface_plane``). Trunk: the circle of foot centres
    (``radius``: the trunk's radius plus the foot's) about an axis along the body's x, allowed a slope
    against it: ``z = z_a + b x + sqrt(radius^2 - (y - y_a)^2)``, (y_a, z_a, b) by Gauss-Newton from the
    centred guess. A foot target beside the body's centre line then lands where the trunk curves away."""
    idx = [j for j in range(4) if support[j]]
    if len(idx) < 3:
        return None
    m = np.asarray(measured_body, float)[idx]
    if radius <= 0.0:
        a, b, c = surface_plane(measured_body, support)
        return lambda x, y: a + b * x + c * y
    ya, b = 0.0, 0.0
    za = float(np.mean(m[:, 2] - np.sqrt(np.maximum(radius ** 2 - m[:, 1] ** 2, 0.0))))
    for _ in range(8):
        dy = m[:, 1] - ya
        root = np.sqrt(np.maximum(radius ** 2 - dy ** 2, 1e-9))
        res = za + b * m[:, 0] + root - m[:, 2]
        J = np.column_stack([dy / root, np.ones(len(idx)), m[:, 0]])   # d res / d (ya, za, b)
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        ya, za, b = ya + step[0], za + step[1], b + step[2]
        if np.max(np.abs(step)) < 1e-7:
            break

    def depth(x, y):
        return za + b * x + math.sqrt(max(radius ** 2 - (y - ya) ** 2, 0.0))
    return depth


def strain(refs_body, measured_body, support) -> np.ndarray:
    """The part of the supporting feet's tracking errors that no rigid motion of the body explains.

    Gripped feet cannot move on the bark, so whatever their legs' references ask beyond one rigid
    motion of the body is strain: forces between the claws. In the surface plane (x, y) the rigid
    part is the best-fitting rotation and translation (2D Procrustes); along the normal a plane
    ``a + b x + c y``. Returns (4, 3) residuals, measured minus explained (zero for other legs)."""
    idx = [j for j in range(4) if support[j]]
    out = np.zeros((4, 3))
    if len(idx) < 3:
        return out
    P, Q = np.asarray(refs_body, float)[idx], np.asarray(measured_body, float)[idx]
    pc, qc = P[:, :2].mean(axis=0), Q[:, :2].mean(axis=0)
    a, b = P[:, :2] - pc, Q[:, :2] - qc
    th = math.atan2(float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])), float(np.sum(a * b)))
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    out[idx, :2] = b - a @ R.T
    A = np.column_stack([np.ones(len(idx)), P[:, 0], P[:, 1]])
    coef, *_ = np.linalg.lstsq(A, Q[:, 2] - P[:, 2], rcond=None)
    out[idx, 2] = (Q[:, 2] - P[:, 2]) - A @ coef
    return out


def foot_path(theta, stride, p: FootPathParams):
    """Foot centre (x, y, z) in the hip frame at phase theta (0 = touchdown) for a straight stride."""
    theta = np.mod(np.asarray(theta, float), 1.0)
    duty = p.duty_factor
    stance = theta < duty
    u = np.clip((theta - duty) / (1.0 - duty), 0.0, 1.0)
    x = np.where(stance, stride / 2.0 - stride * theta / duty,
                 -stride / 2.0 + stride * (u - np.sin(2.0 * np.pi * u) / (2.0 * np.pi)))
    z = np.where(stance, -p.depth, -p.depth + p.lift * np.sin(np.pi * u))
    return x, np.full_like(x, p.lateral), z


class FootTracker:
    """Foot positions (hip frames) moved incrementally: every stance foot by the same rigid motion.

    Stance: the foot is world-fixed, so in the body frame it moves by the inverse of the body's
    displacement (``move_world_point``); nothing forces a posture on gripped feet. Swing: from the
    lift-off point to the touchdown target along the swing curve, the target fixed at lift-off
    (``set_target``) and movable by a support search.
    """

    def __init__(self, p: FootPathParams, g: LegGeometry | None = None):
        self.p = p
        self.g = g or LegGeometry()
        self.feet = None          # (4, 3) hip-frame foot centres
        self.liftoff = np.zeros((4, 3))
        self.target = np.zeros((4, 3))
        self.neutrals = None      # (4, 3) hip-frame neutral points
        self.origin = np.zeros((4, 3))  # where a support search started (world-fixed, hip frame)
        self._searching = np.zeros(4, bool)
        self._swinging = np.zeros(4, bool)
        self._gripped = np.zeros(4, bool)
        self._aim = np.zeros((4, 3))      # where each swing aimed (hip frame, at lift-off time)
        self._planed = np.zeros(4, bool)  # the swing's target depth came from the surface plane
        self.range_limited = False        # the last update held the body: a stance foot at the end of its reach
        self.surface_z = np.full(4, np.nan)  # where the fitted surface lies under each swing's target (hip z)
        self._aimed = np.zeros(4, bool)   # _aim holds the last swing's aim (cleared once the foot grips)

    def capture(self, feet) -> None:
        """Start from measured feet: they also set each leg's neutral point (beside the hip, at the
        outward reach and depth the foot stood at: on a trunk, where the surface is)."""
        self.feet = np.array(feet, dtype=float).reshape(4, 3)
        self.target = self.feet.copy()
        self.liftoff = self.feet.copy()
        self.neutrals = self.feet.copy()
        self.neutrals[:, 0] = 0.0
        if self.p.hug > 0.0:
            if self.p.surface_radius > 0.0:
                self._widen_on_trunk()
            self.neutrals[:, 2] = self._hug_depth(hip_to_body(self.neutrals, self.g)[:, 1])

    def _widen_on_trunk(self) -> None:
        """On a trunk the feet start close beside the body (the surface falls away to the sides); step
        them out as far as ``lateral`` where the leg still reaches the trunk's circle with every joint
        ``joint_margin`` inside its range and the bark under the foot slopes no more than
        ``max_foot_tilt`` against the body (the claw closes in the leg's plane): a wider stance turns
        the hips' torque into more force on the bark and needs less hip rotation for the same stride."""
        rf = self.p.surface_radius + self.g.foot_radius
        widest = rf * math.sin(self.p.max_foot_tilt) - self.g.hip_y    # the bark's slope under the foot
        for k in range(4):
            y0 = float(self.neutrals[k, 1])
            for y in np.arange(max(min(self.p.lateral, widest), y0), y0 - 1e-9, -0.005):
                yb = LEG_SIDE[k] * (self.g.hip_y + y)
                z = float(self._hug_depth(np.array([yb]))[0])
                if self.reachable(k, (0.0, y, z)):
                    self.neutrals[k, 1] = y
                    break

    def _on_surface(self, k: int, target, depth) -> np.ndarray:
        """The touchdown target moved onto the fitted surface (``depth(x, y)``, body frame). Where the
        surface there is out of the leg's reach (a trunk falling away under a wide foot while the body
        still stands high), the target moves inward, towards the hip, until the leg reaches it."""
        out = np.array(target, float)
        y_in = min(float(out[1]), float(self.feet[k, 1]))
        for y in np.linspace(float(out[1]), y_in, 8):
            cand = np.array([out[0], y, 0.0])
            cand[2] = float(depth(*hip_to_body(np.tile(cand, (4, 1)), self.g)[k, :2]))
            if self.reachable(k, cand):
                return cand
        cand[2] = float(depth(*hip_to_body(np.tile(cand, (4, 1)), self.g)[k, :2]))
        return cand

    def stride_limit(self) -> float:
        """Longest stance stride the hips can turn through (``joint_margin`` inside their range) with
        every neutral point centred in its stance [m]."""
        if self.neutrals is None:
            return self.p.max_stride
        y = float(np.min(self.neutrals[:, 1]))
        return 2.0 * y * math.tan(max(self.g.q1_limit - self.p.joint_margin, 0.05))

    def _hug_depth(self, y_body) -> np.ndarray:
        """Neutral foot depths with the body ``hug`` above the surface at its centre line: on a flat
        surface all alike, on a trunk (``surface_radius``) on the trunk's circle at each foot's side."""
        p = self.p
        if p.surface_radius <= 0.0:
            return np.full(len(y_body), -p.hug)
        rf = p.surface_radius + self.g.foot_radius          # foot centres ride on this circle
        d = rf + p.hug                                       # the trunk axis below the body origin
        y = np.clip(np.abs(np.asarray(y_body, float)), 0.0, 0.95 * rf)
        return -d + np.sqrt(rf * rf - y * y)

    def neutral(self, k: int) -> np.ndarray:
        """Leg k's neutral foot point (hip frame)."""
        if self.neutrals is None:
            return np.array([0.0, self.p.lateral, -self.p.depth])
        return self.neutrals[k].copy()

    def touchdown_target(self, k: int, v, w, stance_time: float) -> np.ndarray:
        """Hip-frame target: the neutral point carried half a stance ahead by the body's motion."""
        n_body = hip_to_body(np.tile(self.neutral(k), (4, 1)), self.g)[k]
        ahead = move_body(n_body, v, w, stance_time / 2.0)
        return body_to_hip(np.tile(ahead, (4, 1)), self.g)[k]

    def update(self, swing_u, swinging, v, w, ds: float, stance_time: float, offsets=None,
               retry=None, gripped=None, dt: float = 0.0, measured=None, surface=None,
               plane=None) -> np.ndarray:
        """New foot positions: swings from ``swing_u`` (0..1); stance feet by the body's motion with
        twist (v, w) over ``ds`` s of CPG time; ``offsets`` (4, 3) hip-frame touchdown offsets;
        ``retry`` legs reach again from where their claw found nothing (search offsets from there).
        A touchdown aims ``press`` into the surface so that the foot lands on it; when its claw
        grips (``gripped`` turns true) its reference becomes where the foot really is
        (``measured``, hip frame), so a gripped foot is never strained against its anchor. The
        supporting feet then bring the body back to its standoff: their common depth error to the
        neutral points is corrected at ``standoff_rate`` (one translation along the body normal for
        every stance foot: a rigid motion). ``surface`` (4,): where the surface lies off each leg's
        neutral depth (``surface_offsets``); swings aim there. ``plane``: the surface as the gripped
        feet show it (``fit_surface``: depth(x, y), body frame); when given, a swing that begins
        aims at its depth there (``press`` into it) instead of the neutral depth."""
        if self.feet is None:
            self.capture(np.column_stack(foot_path(np.zeros(4), 0.0, self.p)))
        swing_u = np.asarray(swing_u, float)
        off = np.zeros((4, 3)) if offsets is None else np.asarray(offsets, float)
        retry = np.zeros(4, bool) if retry is None else np.asarray(retry, bool)
        stance = ~np.asarray(swinging, bool)
        if gripped is not None:
            g = np.asarray(gripped, bool)
            if measured is not None:
                new = stance & g & ~self._gripped
                self.feet[new] = np.asarray(measured, float)[new]
                self._aimed[new] = False
            self._gripped = g.copy()
            sup = stance & g
            if measured is not None and dt > 0.0 and self.p.strain_relief > 0.0:
                # let the references of gripped feet give way to the strain (never to the rigid motion)
                e = strain(hip_to_body(self.feet, self.g), hip_to_body(measured, self.g), sup)
                k = min(1.0, dt / self.p.strain_relief)
                self.feet = body_to_hip(hip_to_body(self.feet, self.g) + k * e, self.g)
            if dt > 0.0 and sup.sum() >= 3 and self.neutrals is not None:
                self._restore_attitude(stance, sup, dt)
        self.range_limited = False
        if ds > 0.0:
            moved = body_to_hip(move_world_point(hip_to_body(self.feet, self.g), v, w, ds), self.g)
            # the body moves only as far as every stance foot stays within its leg's reach: a foot at the
            # end of its range holds the body until its leg lifts off (the gait's timing goes on)
            self.range_limited = any(stance[k] and not self.reachable(k, moved[k]) and self.reachable(k, self.feet[k])
                                     for k in range(4))
            if not self.range_limited:
                self.feet[stance] = moved[stance]
                self.origin = body_to_hip(move_world_point(hip_to_body(self.origin, self.g), v, w, ds), self.g)
        for k in range(4):
            if not swinging[k]:
                continue
            if not self._swinging[k]:
                self.liftoff[k] = self.feet[k]
                if retry[k]:
                    if not self._searching[k]:
                        # search from where the foot landed, at the depth its swing aimed for (the reach
                        # that follows each try finds the surface again)
                        # (a regrip after a slip starts from where the foot stands: its swing is long over)
                        z = self._aim[k, 2] if self._aimed[k] else self.feet[k, 2]
                        self.origin[k] = [self.feet[k, 0], self.feet[k, 1], z]
                        self._searching[k] = True
                    self.target[k] = self.origin[k]
                    self._planed[k] = False
                    if plane is not None:
                        # the search offsets along and across the surface as the gripped feet show it,
                        # "deeper" below it
                        probe = self._on_surface(k, self.origin[k] + off[k], plane)
                        self.surface_z[k] = probe[2] + min(off[k, 2], 0.0)
                        self.target[k] = probe - off[k]
                        self.target[k, 2] = probe[2] - off[k, 2] + min(off[k, 2], 0.0)
                        self._planed[k] = True
                else:
                    self._searching[k] = False
                    self.target[k] = self.touchdown_target(k, v, w, stance_time)
                    if plane is not None:
                        self.target[k] = self._on_surface(k, self.target[k], plane)
                        self.surface_z[k] = self.target[k, 2]
                        self._planed[k] = True
                    else:
                        self._planed[k] = False
            u = float(np.clip(swing_u[k], 0.0, 1.0))
            goal = self.target[k] + off[k]
            goal[2] -= self.p.press
            if surface is not None and not retry[k] and not self._planed[k]:
                goal[2] += surface[k]
            self._aim[k] = goal
            self._aimed[k] = True
            s = u - math.sin(2.0 * math.pi * u) / (2.0 * math.pi)
            pos = self.liftoff[k] + (goal - self.liftoff[k]) * s
            pos[2] += self.p.lift * math.sin(math.pi * u) ** 2
            self.feet[k] = pos
        self._swinging = np.array(swinging, dtype=bool)
        return self.feet.copy()

    def _restore_attitude(self, stance, sup, dt: float) -> None:
        """Bring the body back to its standoff and parallel to the surface: one small rigid motion of
        every stance foot (a translation along the normal at ``standoff_rate`` and rotations about the
        body's y and x axes at ``attitude_rate``) that moves the plane through the supporting feet
        towards the plane through their neutral points. Without it the body's pitch against the surface
        drifts, and moving along its own x axis then drives it into the surface or off it."""
        body = hip_to_body(self.feet, self.g)
        goal = hip_to_body(self.neutrals, self.g)
        idx = np.nonzero(sup)[0]
        A = np.column_stack([np.ones(len(idx)), body[idx, 0], body[idx, 1]])
        now, *_ = np.linalg.lstsq(A, body[idx, 2], rcond=None)
        want, *_ = np.linalg.lstsq(A, goal[idx, 2], rcond=None)
        turn = self.p.attitude_rate * dt
        phi = float(np.clip(now[1] - want[1], -turn, turn))     # about y: lowers the slope along x
        psi = float(np.clip(want[2] - now[2], -turn, turn))     # about x: raises the slope along y
        cy, sy, cx, sx = math.cos(phi), math.sin(phi), math.cos(psi), math.sin(psi)
        R = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]]) @ np.array(
            [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
        moved = body @ R.T
        centre = np.mean(body[idx], axis=0)
        moved += centre - centre @ R.T          # rotate about the supporting feet's centre
        step = self.p.standoff_rate * dt
        moved[:, 2] += float(np.clip(np.mean(goal[idx, 2] - moved[idx, 2]), -step, step))
        new = body_to_hip(moved, self.g)
        self.feet[stance] = new[stance]

    def reachable(self, k: int, point) -> bool:
        """The leg reaches ``point`` (hip frame) with every joint ``joint_margin`` inside its range."""
        try:
            q = inverse(*(np.array([float(x)]) for x in point), self.g)
        except ValueError:
            return False
        return self.g.within_limits(*q, margin=self.p.joint_margin)

    def joint_angles(self):
        return inverse(self.feet[:, 0], self.feet[:, 1], self.feet[:, 2], self.g)


class ClawCoordinator:
    """Per-leg claw states, the claw-safety invariant and the decision whether the CPG may advance."""

    def __init__(self, p: ClawParams | None = None):
        self.p = p or ClawParams()
        self.state = [LegState.STANCE] * 4
        self.since = [0.0] * 4          # time the current state began
        self.grip_since = [None] * 4
        self.tries = [0] * 4
        self.failed_leg = None
        self.report = ''
        self.search = np.zeros((4, 3))  # (along the motion, outward, deeper) offsets [m]
        self.claw_cmd = np.zeros(4)     # rad per leg
        self.gripping = [False] * 4
        self._grip_angle = [0.0] * 4
        self._held_angle = [None] * 4   # angle at which a confirmed grip stopped
        self._lost = [False] * 4
        self.slips = 0
        self.last_slip = ''
        self.due = np.zeros(4, bool)
        self._in_window = np.zeros(4, bool)
        self.swing_u = np.zeros(4)
        self.waits = 0
        self.no_support_events = 0
        self.hold_reason = ''
        self.waiting_grip = [False] * 4
        self.reached = np.zeros(4)      # how far a landed foot went on into the surface [m]
        self.blocked = np.zeros(4, int)  # successive frames a reaching foot was blocked by the surface
        self.min_gripping_seen = 4
        self.reach_check = None         # callable(k, search offset) -> bool, set by the controller
        self.model_contact = np.zeros(4, bool)  # the last touchdown was judged from the fitted surface only
        self._pattern = [SEARCH_PATTERN] * 4
        self._pidx = [0] * 4            # next entry of the leg's search pattern

    # -- sensing --------------------------------------------------------------------------------
    def observe(self, t: float, claw_angle, claw_speed, claw_switch):
        """Update grip judgements from the claw potentiometers, speeds and lower switches."""
        p = self.p
        for k in range(4):
            closed_cmd = self.claw_cmd[k] < 1e-6
            a = float(claw_angle[k])
            tripped = claw_switch[k] < -0.5
            held = self._held_angle[k]
            if held is not None:
                # a confirmed grip: it holds while the claw stays where the bark stopped it
                if closed_cmd and not tripped and a > p.grip_detect and a > held - p.slip_angle:
                    continue
                if closed_cmd and self.state[k] == LegState.STANCE:
                    self._lost[k] = True   # closed on past the bark or tripped: it let go
                self._clear(k)
                continue
            looks = closed_cmd and a > p.grip_detect and abs(claw_speed[k]) < p.grip_speed and not tripped
            if looks and self.grip_since[k] is not None and abs(a - self._grip_angle[k]) <= p.grip_still:
                if t - self.grip_since[k] >= p.settle_time:
                    self.gripping[k] = True
                    self._held_angle[k] = a
            elif looks:
                self.grip_since[k], self._grip_angle[k] = t, a
            else:
                self.grip_since[k] = None

    def _clear(self, k: int):
        self.gripping[k] = False
        self._held_angle[k] = None
        self.grip_since[k] = None

    def n_gripping(self, exclude: int | None = None) -> int:
        return sum(1 for j in range(4) if j != exclude and self.gripping[j])

    # -- the invariant, in one place -------------------------------------------------------------
    def _may_open(self, k: int, gated: bool) -> bool:
        """Open leg k's claw if that leaves at least min_grips claws gripping; the leg then counts as
        not gripping from this instant (so a second leg asking in the same tick sees it)."""
        if gated and self.n_gripping(exclude=k) < self.p.min_grips:
            return False
        self._clear(k)
        self.claw_cmd[k] = self.p.claw_open
        return True

    def step(self, t: float, dt: float, in_swing_window, swing_time: float, claw_switch, gated: bool = True,
             contact=None, reach_rate=None):
        """Advance the leg states by one control period ``dt``.

        ``in_swing_window[k]``: leg k's CPG phase is in its swing part; entering it makes a lift-off
        due (latched until done). A swing, once started, runs for ``swing_time`` seconds on its own
        clock (``self.swing_u`` 0 -> 1), so a held CPG never freezes a foot in the air; then the leg
        touches down. ``gated``: bark with sensors; otherwise lift-off and touchdown follow the
        phase with no waiting. ``contact[k]``: leg k's foot is blocked by the surface (its joint
        sensors lag its reference into the surface); None: always. ``reach_rate[k]``: how fast leg k's
        foot goes on into the surface while it reaches [m/s] (None: ``reach_speed``). Returns True when
        the CPG may advance (stance feet move)."""
        p = self.p
        hold = []
        self.waiting_grip = [False] * 4
        entering = np.asarray(in_swing_window, bool) & ~self._in_window
        self._in_window = np.asarray(in_swing_window, bool).copy()
        self.due |= entering
        for k in range(4):
            s = self.state[k]
            if s == LegState.FAILED:
                hold.append(self.report)
            elif s == LegState.STANCE:
                if gated and self._lost[k]:
                    # a gripping claw let go (slipped): reopen and grip again where it is, the gait waits
                    self._lost[k] = False
                    self.slips += 1
                    self.last_slip = f'LEG{k + 1} lost its grip at t={t:.2f} s: regripping'
                    self.tries[k] = 0
                    self.search[k] = 0.0
                    self._open(k, LegState.RETRY, t, gated)
                    hold.append(f'LEG{k + 1} regripping after a slip')
                elif self.due[k]:
                    if self._may_open(k, gated):
                        self.due[k] = False
                        self.swing_u[k] = 0.0
                        self._enter(k, LegState.SWING, t)
                    else:
                        hold.append(f'LEG{k + 1} waits to lift off: {self.n_gripping(k)} other claws grip, '
                                    f'{p.min_grips} needed')
                        self.waits += 1
            elif s == LegState.SWING:
                self.swing_u[k] = min(1.0, self.swing_u[k] + dt / max(swing_time, 1e-3))
                if self.swing_u[k] >= 1.0:
                    if gated:
                        self.reached[k], self.blocked[k] = 0.0, 0
                        self._enter(k, LegState.REACH, t)
                    else:
                        self._close(k, t, LegState.STANCE)
            elif s == LegState.REACH:
                # on the surface or still above it: close the claw once the foot is pressed on it
                # first it waits ``reach_settle`` for the swing's own tracking lag to die out, so that
                # only the surface can hold the foot back; then it goes on into the surface
                self.waiting_grip[k] = True
                settled = t - self.since[k] >= p.reach_settle
                if settled:
                    self.blocked[k] = self.blocked[k] + 1 if contact is None or contact[k] else 0
                    if self.blocked[k] < p.contact_frames:
                        rate = p.reach_speed if reach_rate is None else float(reach_rate[k])
                        self.reached[k] += rate * dt
                if self.blocked[k] >= p.contact_frames or self.reached[k] >= p.reach_depth:
                    self._close(k, t)
            elif s == LegState.TOUCHDOWN:
                # the foot is on the bark, its claw closing: it moves with the stance feet and the gait
                # goes on (the invariant keeps the next claw shut until this one grips)
                if self.gripping[k]:
                    self.tries[k] = 0
                    self.search[k] = 0.0
                    self._enter(k, LegState.STANCE, t)
                else:
                    self.waiting_grip[k] = True
                    if claw_switch[k] < -0.5 or t - self.since[k] > p.close_timeout:
                        self.no_support_events += 1
                        if not self._search(k):
                            self._fail(k, t)
                            hold.append(self.report)
                        else:
                            self._open(k, LegState.RETRY, t, gated)
                            hold.append(f'LEG{k + 1} searching for a support point (try {self.tries[k]}/{p.max_tries})')
            elif s == LegState.RETRY:
                hold.append(f'LEG{k + 1} searching for a support point (try {self.tries[k]}/{p.max_tries})'
                            if self.tries[k] else f'LEG{k + 1} regripping after a slip')
                self.swing_u[k] = min(1.0, self.swing_u[k] + dt / max(p.reopen_time, 1e-3))
                if self.swing_u[k] >= 1.0:
                    self.reached[k], self.blocked[k] = 0.0, 0
                    self._enter(k, LegState.REACH, t)
        self.hold_reason = hold[0] if hold else ''
        self.min_gripping_seen = min(self.min_gripping_seen, self.n_gripping())
        return not hold

    def _open(self, k: int, state: LegState, t: float, gated: bool):
        # reopening a leg that already lost its grip (or never had one) leaves the others as they are
        self._clear(k)
        self.claw_cmd[k] = self.p.claw_open
        self.swing_u[k] = 0.0
        self._enter(k, state, t)

    def _close(self, k: int, t: float, state: LegState = LegState.TOUCHDOWN):
        self.claw_cmd[k] = 0.0
        self._enter(k, state, t)

    @property
    def swinging(self) -> np.ndarray:
        """Legs whose foot is off the surface, moving to a target: in swing or reaching again."""
        return np.array([s in (LegState.SWING, LegState.RETRY) for s in self.state])

    def _search(self, k: int) -> bool:
        """Next reachable offset of the search pattern; False when the tries are used up."""
        p = self.p
        if self.tries[k] == 0:
            # a foot that only the fitted surface said was on the bark (its leg felt nothing) most likely
            # stopped short of it: deeper first
            self._pattern[k] = (DEEPER_FIRST if self.model_contact[k] else SEARCH_PATTERN)
            self._pidx[k] = 0
        # offsets the leg cannot reach are skipped without using up a try
        while self.tries[k] < p.max_tries and self._pidx[k] < len(self._pattern[k]):
            a, o, d = self._pattern[k][self._pidx[k]]
            self._pidx[k] += 1
            off = np.array([a * p.search_step, o * p.search_step, d * p.search_depth])
            if self.reach_check is None or self.reach_check(k, off):
                self.tries[k] += 1
                self.search[k] = off
                return True
        return False

    def _fail(self, k: int, t: float):
        self.failed_leg = k
        for j in range(4):
            self._enter(j, LegState.FAILED, t)
            self.claw_cmd[j] = 0.0
        n = self.n_gripping(exclude=k)
        secure = 'the robot is held' if n >= 3 else 'NOT SECURE: fewer than three claws hold the robot'
        self.report = (f'support point not found on LEG{k + 1} after {self.tries[k]} tries: stopped, claws closed, '
                       f'{n} claws gripping ({secure})')

    def _enter(self, k: int, state: LegState, t: float):
        self.state[k] = state
        self.since[k] = t

    def reset(self):
        check = self.reach_check
        self.__init__(self.p)
        self.reach_check = check


def leg_phases(sigma: float, sigma_up, period: float, duty: float) -> np.ndarray:
    """theta per leg (0 = touchdown) from base time sigma, each leg's last upward H crossing and the
    base period."""
    psi = np.mod((sigma - np.asarray(sigma_up, float)) / period, 1.0)
    return np.mod(psi - (1.0 - duty) / 2.0, 1.0)
