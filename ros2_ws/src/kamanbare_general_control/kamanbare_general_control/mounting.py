"""Mounting: from standing on the ground in front of a bark surface onto it (ROS-free).

A stage sequence of foot targets in the hip frames (``kinematics``: x forward, y outward, z the
body normal), each reached along a smooth path and checked with the robot's own sensors (the joint
potentiometers, the claw judgement of ``climbing.ClawCoordinator.observe``); every stage (every
reach try) has a timeout, and a stage that cannot finish stops the sequence with every claw closed
and a report that names the stage, the leg and the reason. A claw the sequence has seen grip that
is then judged lost stops it too.

Why this sequence (measured in the sim; README, "Mounting"): the claw finger sweeps in the leg's
plane, which always contains the body normal; with the body level its tip cannot point far enough
into a wall in front of it to hook (a coarse grid search over the hip, elevation, knee and claw
angles found none below about 40 degrees of body pitch). So the robot first rears up:

1. ``rear_up``: front feet pressed down and drawn back, rear legs lifted: the body pitches nose up
   (about 43 degrees in the sim), its rear edge on the ground, its nose at the surface.
2. ``reach LEG1``: the leg lifts, swings to its reach point, then goes on along its approach until
   the joint sensors show the foot blocked by the surface (its lag behind its reference along the
   approach grows at ``block_rate`` of the reach speed or more over the last ``block_window``, and is
   ``contact_depth`` more than at the start of the reach, for ``contact_frames`` frames: a leg
   reaching out lags more and more under its own weight too, but slowly), or the reach pushes the
   body (a gripped foot's tracking error changes by ``strain_limit`` since the reach began: the
   push levers the other claws off the bark; a swing that pushes the body by ``swing_strain``, two
   claws or more gripping, stops where it is and closes there), or it has gone ``reach_depth``
   further; the claw closes and must be judged gripping within ``close_timeout``; a claw that
   shuts on nothing (end switch) reopens and tries again ``retry_step`` further, up to ``max_tries``
   (LEG2 meanwhile presses further down, ``BRACE``: alone it holds the nose up). Every reach keeps
   its references ``reach_margin`` inside the joint limits (a joint on its stop lags as a blocked
   foot does, and the front reach runs along the hip's stop).
3. ``pull``: the gripped front leg draws the nose up.
4. ``reach LEG2``: aimed at the mirror image of the gripped front foot (measured), as in 2.
5. ``pull_up``: both front feet draw the body ``pull_up`` forward: it pitches to 60-85 degrees.
6. ``reach LEG3``, ``reach LEG4``: the rear legs reach toward the surface straight down the body
   normal, ``rear_radius`` from the hip, from ``rear_hover`` above the gripped front feet's depth
   (the canela along the normal, so the claw finger closes into the bark; LEG4 towards the mirror
   image of LEG3's gripped foot); a second try reaches out and down from the lift point as before.
   Until here no gripping claw opens: the count of gripping claws only grows.
7. ``straighten``: the plane through the four gripped feet (body frame) is the surface. The body is
   moved, as one rigid motion, to lie parallel to it ``hug`` (up to ``hug_max``) above the foot
   centres, its rear edge (which rests on the ground) on a straight line to ``clearance`` above the
   ground, the ground taken perpendicular to the surface (a wall, a trunk), raised further along the
   surface where that keeps every joint within its limits and the rear knees off the ground on the
   whole path; the gripped feet give way to strain on the way (``strain_relief``). When no such path
   exists, the front feet first ``restep`` up the surface (one at a time, the three other claws
   gripping) by the least of ``step_ups`` that makes one, up to ``step_rounds`` times.
8. ``settle LEGk``: each foot in turn (three claws gripping) steps to its neutral point beside its
   hip, ``lateral`` outward: the posture the climbing gait starts from.
9. ``standoff``: the body closes in along the surface normal to ``hug`` above the foot centres.

Then the controller hands over to the climbing gait. From the third grip on, at least three claws
grip at every instant (a leg opens only while the three others grip).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from kamanbare_description.kinematics import LegGeometry, forward, inverse
from kamanbare_description.model import BODY

from .climbing import body_to_hip, hip_to_body, strain

# Key postures (joint angles q1, q2, q3 per leg), found in the sim on a wall started on the ground
REAR_UP_FRONT = (-0.6, -0.9, -0.8)     # front feet pressed down and drawn back: the nose rises
REAR_UP_REAR = (0.0, 1.1, 0.3)         # rear legs lifted: the rear edge of the body on the ground
BRACE = (-0.6, -1.1, -0.75)            # the second front leg pressed down further for the first one's later reach tries
LIFT = (0.0, 0.9, 0.3)                 # a leg lifted clear before it swings to its reach point
FRONT_REACH = (0.75, 0.45, 0.3)        # the front reach point: the claw hooks a surface ahead when pitched
PULL = (0.75, 0.05, 0.3)               # a gripped front leg drawing the nose up
_G = LegGeometry()
JOINT_LIMITS = ((-_G.q1_limit, _G.q1_limit), tuple(_G.q2_limits), tuple(_G.q3_limits))   # rad, jk1 jk2 jk3: the URDF's
KNEE_HALF = 0.012                      # m: the thigh (coxa2) box's half height at the knee, and a little
REAR_EDGE = np.array([-BODY.x / 2.0, 0.0, -BODY.z / 2.0])   # the body box's rear lower edge (base_link)
REAR_REACH = (0.10, 0.14, -0.14)       # the rear legs' reach point: a foot point (hip frame) below the hip
REACH_FRACTION = 0.97                  # a reaching foot's target stays within this share of the leg's length from jk2


@dataclass
class MountParams:
    rear_up_time: float = 3.0      # s to move into the reared posture
    settle_time: float = 0.5       # s to hold still after a posture change
    swing_time: float = 1.0        # s: a leg's lift and swing to its reach point
    pull_time: float = 1.5         # s: the gripped front leg draws the nose up
    pull_up: float = 0.15          # m: with both front claws gripping, the front feet draw the body this far forward
    pull_up_time: float = 3.0      # s
    reach_speed: float = 0.01      # m/s: the foot goes on along its approach until blocked
    reach_depth: float = 0.03      # m: the furthest it goes on before the claw closes all the same
    contact_depth: float = 0.002   # m: a foot this far behind its reference along the approach is blocked
    contact_frames: int = 3        # successive sensor frames blocked
    block_window: float = 0.15     # s: the lag's growth rate is fitted over this window
    block_rate: float = 0.6        # blocked: the lag grows at this fraction of reach_speed or more
    strain_limit: float = 0.003    # m: a gripped foot pushed this far off where it was when a reach began
    swing_strain: float = 0.006    # m: ... when a swing began (the swing's own motion rocks the body a little)
    close_timeout: float = 1.0     # s for a closing claw to be judged gripping
    max_tries: int = 4             # reaches per leg before the sequence stops
    retry_step: float = 0.01       # m: each new try reaches this much further
    stage_timeout: float = 10.0    # s: no stage (no reach try) lasts longer
    hug: float = 0.08              # m: the climbing standoff the body is brought to (foot centres below the origin)
    hug_max: float = 0.12          # m: ... or up to this, when nearer would take a joint past its limits
    straighten_time: float = 5.0   # s: four claws gripping, the body turns parallel to the surface
    strain_relief: float = 0.3     # s: time constant with which the feet give way to strain while it does (0: off)
    clearance: float = 0.01        # m: ... and up along it until its rear edge is this far off the ground
    max_raise: float = 0.12        # m: the furthest it is raised beyond that to keep the joints within limits
    limit_margin: float = 0.05     # rad: planned joint angles stay this far inside the joint limits
    reach_margin: float = 0.03     # rad: a reaching foot's references stay this far inside the joint limits
    rear_radius: float = 0.13      # m: a rear foot reaches down the body normal this far from its hip (canela ~ normal)
    rear_hover: float = 0.04       # m: ... from this far above the depth of the gripped front feet
    rear_depth: float = 0.065      # m: ... at most this far down (within the stage timeout at reach_speed)
    standoff_speed: float = 0.01   # m/s: then the body closes in to ``hug`` above the foot centres
    lateral: float = 0.14          # m: the climbing posture: feet this far outward from their hips
    settle_tolerance: float = 0.02  # m: a foot this near its place in the climbing posture does not step
    step_ups: tuple = (0.03, 0.05, 0.07, 0.09)   # m: front feet steps up the surface tried for a straighten path
    step_rounds: int = 2           # front feet step up at most this many times
    claw_open: float = 0.8         # rad
    probe_standoff: float = 0.015  # m: dismount: the probing rear foot goes down this far off the surface
    probe_depth: float = 0.12      # m: ... and at most this far down it looking for the ground

    def validate(self):
        for name in ('rear_up_time', 'settle_time', 'swing_time', 'pull_time', 'reach_speed', 'reach_depth',
                     'contact_depth', 'close_timeout', 'retry_step', 'stage_timeout', 'claw_open', 'block_window',
                     'block_rate', 'strain_limit', 'swing_strain', 'probe_standoff', 'probe_depth', 'reach_margin',
                     'rear_radius', 'rear_hover', 'rear_depth'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f'mount: {name} must be a finite value >= 0, got {v}')
        if not self.step_ups or any(not (math.isfinite(v) and v > 0.0) for v in self.step_ups):
            raise ValueError("mount: step_ups must be finite steps > 0 m")
        if self.contact_frames < 1 or self.max_tries < 1:
            raise ValueError('mount: contact_frames and max_tries must be >= 1')
        if not (math.isfinite(self.standoff_speed) and self.standoff_speed > 0.0):
            raise ValueError(f'mount: standoff_speed must be > 0 m/s, got {self.standoff_speed}')
        if self.stage_timeout <= 0.0:
            raise ValueError('mount: stage_timeout must be > 0 s')


def _smooth(u: float) -> float:
    u = min(1.0, max(0.0, u))
    return u * u * (3.0 - 2.0 * u)


def feet_of(q, g: LegGeometry) -> np.ndarray:
    """(4, 3) hip-frame foot centres of joint angles q (4, 3)."""
    q = np.asarray(q, float)
    return np.column_stack(forward(q[:, 0], q[:, 1], q[:, 2], g))


def _exp(w) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    w = np.asarray(w, float)
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * (K @ K)


def _log(R) -> np.ndarray:
    """Rotation vector of a rotation matrix (angles below pi)."""
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    th = math.acos(c)
    if th < 1e-9:
        return np.zeros(3)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return v * th / (2.0 * math.sin(th))


class Mounting:
    """The mount sequence. ``start(t, positions)`` from the measured posture, then every tick
    ``update(t, positions, gripping, claw_tripped)`` returns the 16 joint references (claws
    included). ``state``: 'running', 'done' or 'failed' (``report`` says why)."""

    kind = 'mount'
    STAGES = ('rear_up', 'reach LEG1', 'pull', 'reach LEG2', 'pull_up', 'reach LEG3', 'reach LEG4', 'restep LEG1',
              'restep LEG2', 'straighten')

    def __init__(self, params: MountParams | None = None, geometry: LegGeometry | None = None):
        self.p = params or MountParams()
        self.p.validate()
        self.g = geometry or LegGeometry()
        self.state = 'idle'
        self.report = ''
        self.stage = ''
        self.log: list = []          # (t, text) of every stage change
        self.claw_cmd = np.zeros(4)
        self.t_last = None
        self.dt = 0.0
        self.last_gripping = [False] * 4

    # -- helpers ----------------------------------------------------------------------------------
    def _enter(self, stage: str, t: float, sub: str = 'move'):
        self.stage, self.sub, self.t_stage, self.t_sub = stage, sub, t, t
        self.log.append((t, f'{stage}: {sub}'))

    def _sub(self, sub: str, t: float):
        self.sub, self.t_sub = sub, t
        self.log.append((t, f'{self.stage}: {sub}'))

    def _fail(self, t: float, why: str, gripping):
        self.state = 'failed'
        self.claw_cmd[:] = 0.0
        n = int(sum(bool(x) for x in gripping))
        self.report = f'mount stopped at {self.stage}: {why}; claws closed, {n} gripping'
        self.log.append((t, self.report))

    def _ik(self, feet) -> np.ndarray:
        q1, q2, q3 = inverse(feet[:, 0], feet[:, 1], feet[:, 2], self.g)
        return np.column_stack([q1, q2, q3])

    def references(self) -> np.ndarray:
        q = self._ik(self.feet)
        out = np.empty(16)
        out[0::4], out[1::4], out[2::4], out[3::4] = q[:, 0], q[:, 1], q[:, 2], self.claw_cmd
        return out

    # -- the sequence -----------------------------------------------------------------------------
    def start(self, t: float, positions) -> None:
        pos = np.asarray(positions, float)
        self.measured = feet_of(np.column_stack([pos[0::4], pos[1::4], pos[2::4]]), self.g)
        self.feet = self.measured.copy()
        self.move_from = self.feet.copy()
        self.claw_cmd[:] = 0.0
        self.held = set()                      # legs whose claw the sequence has seen grip (and not opened)
        self.state = 'running'
        self.report = ''
        self.t_last = t
        goal = np.array([REAR_UP_FRONT, REAR_UP_FRONT, REAR_UP_REAR, REAR_UP_REAR])
        self.move_to = feet_of(goal, self.g)
        self.move_time = self.p.rear_up_time
        self.order = [1, 0, 2, 3]   # legs by stage after rear_up: 'reach LEG1' is leg index 0, etc.
        self._enter('rear_up', t)

    def _moving(self, t: float) -> bool:
        """Advance the current posture move; True while it is still under way (plus the settle time)."""
        u = (t - self.t_sub) / max(self.move_time, 1e-6)
        s = _smooth(u)
        self.feet = self.move_from + (self.move_to - self.move_from) * s
        return t - self.t_sub < self.move_time + self.p.settle_time

    def _start_move(self, t: float, to, duration: float, sub: str = 'move'):
        self.move_from = self.feet.copy()
        self.move_to = np.asarray(to, float).copy()
        self.move_time = duration
        self._sub(sub, t)

    def update(self, t: float, positions, gripping, claw_tripped) -> np.ndarray:
        pos = np.asarray(positions, float)
        self.measured = feet_of(np.column_stack([pos[0::4], pos[1::4], pos[2::4]]), self.g)
        gripping = [bool(x) for x in gripping]
        self.last_gripping = gripping
        self.dt = 0.0 if self.t_last is None else max(0.0, t - self.t_last)
        self.t_last = t
        if self.state == 'running':
            lost = [j for j in self.held if not gripping[j] and not (self.stage.endswith(f'LEG{j + 1}'))]
            lost = self._tolerated(lost, t, gripping)
            if lost:
                self._fail(t, f'LEG{lost[0] + 1} lost its grip ({self.sub})', gripping)
            elif t - self.t_stage > self.p.stage_timeout:
                self._fail(t, f'stage timed out after {self.p.stage_timeout:g} s ({self.sub})', gripping)
            else:
                self._step(t, gripping, [bool(x) for x in claw_tripped])
        try:
            return self.references()
        except ValueError as exc:
            if self.state == 'running':
                self._fail(t, f'foot target out of reach ({exc})', gripping)
            self.feet = self.measured.copy()
            return self.references()

    def _step(self, t: float, gripping, tripped):
        st = self.stage
        if st == 'rear_up':
            if not self._moving(t):
                self._begin_reach(0, t, feet_of([FRONT_REACH], self.g)[0])
            return
        if st == 'straighten':
            self._straighten(t, gripping)
            return
        if st == 'standoff':
            if not self._moving(t):
                self._finish(t)
            return
        if st == 'pull_up':
            if not self._moving(t):
                self._begin_rear_reach(2, t, np.array(REAR_REACH, float))
            return
        if st == 'pull':
            if not self._moving(t):
                mirror = self.measured[0].copy()     # the gripped front foot, mirrored onto the other side
                self._begin_reach(1, t, mirror, also=feet_of([FRONT_REACH], self.g))
            return
        if st.startswith(('reach', 'restep', 'settle')):
            self._reach(t, gripping, tripped)

    def _begin_reach(self, k: int, t: float, point, lift=None, direction=None, name: str = 'reach', also=(),
                     depth: float | None = None, also_directions=None):
        """Leg k: claw open, foot to ``lift`` (default the LIFT posture), then to ``point``, then on along
        ``direction`` (default: from the lift point to ``point``) until the surface blocks it, at most ``depth``
        (default ``reach_depth``). Retries go ``retry_step`` further each, alternating between ``point`` and the
        points in ``also`` (approached along ``also_directions``, default from the lift point)."""
        self.leg = k
        self.tries = 0
        self.points = [np.asarray(x, float) for x in (point, *also)]
        self.directions = [direction] + list(also_directions if also_directions is not None else [None] * len(also))
        self.depth = self.p.reach_depth if depth is None else float(depth)
        self.lift_point = feet_of([LIFT], self.g)[0] if lift is None else np.asarray(lift, float)
        self._aim(0)
        self._enter(f'{name} LEG{k + 1}', t, 'lift')
        self.held.discard(k)
        self.claw_cmd[k] = self.p.claw_open
        to = self.feet.copy()
        to[k] = self.lift_point
        self._start_move(t, to, self.p.swing_time / 2.0, 'lift')

    def _begin_rear_reach(self, k: int, t: float, aim):
        """Rear leg k reaches for the surface with its canela along the body normal: the claw finger sweeps in
        the leg's plane on the outer side of the canela, and with the canela tilted outward (as a reach out and
        down ends) the finger closes beside the bark instead of into it. The foot goes to ``rear_radius`` from
        the hip towards ``aim`` (hip frame), ``rear_hover`` above the depth of the gripped front feet (the body
        is nearly parallel to the surface by now), then straight down the body normal (there the canela stays
        within a few degrees of it) until blocked, at most ``rear_depth``. A second try reaches as the mount
        always did (from the lift point towards ``aim``, no closer to the hip); later tries go further."""
        p = self.p
        aim = np.asarray(aim, float)
        heading = math.atan2(float(aim[0]), float(aim[1]))
        front = [float(self.measured[j][2]) for j in (0, 1) if j in self.held]
        depth = min(front) if front else float(aim[2])
        z = min(-0.03, depth + p.rear_hover)
        hover = np.array([p.rear_radius * math.sin(heading), p.rear_radius * math.cos(heading), z])
        down = np.array([0.0, 0.0, -1.0])
        self._begin_reach(k, t, hover, direction=down, also=[aim], depth=p.rear_depth, also_directions=[None])
        self.log.append((t, f'LEG{k + 1} reach: hover {np.round(hover, 3).tolist()}, down at most {p.rear_depth:g} m'))

    def _aim(self, i: int):
        self.point = self.points[i % len(self.points)]
        direction = self.directions[i % len(self.directions)]
        d = self.point - self.lift_point if direction is None else np.asarray(direction, float)
        self.direction = d / max(float(np.linalg.norm(d)), 1e-9)

    def _reach(self, t: float, gripping, tripped):
        p, k = self.p, self.leg
        if self.sub == 'lift':
            if not self._moving(t):
                to = self.feet.copy()
                self._aim(self.tries)
                further = (self.tries // len(self.points)) * p.retry_step
                to[k] = self._inside_limits(self.point + self.direction * further)
                self._start_move(t, to, p.swing_time / 2.0, 'swing')
                self.err0 = {j: (self.feet[j] - self.measured[j]).copy() for j in self.held}
        elif self.sub == 'swing':
            if len(self.held - {k}) >= 2 and self._pushed(k, p.swing_strain):
                # the swinging foot met the surface (or something) on its way and pushes the body: it stops
                # where it is and closes there (judged only with two claws holding: on a single claw the
                # body swings with the leg's own motion)
                self.feet[k] = self.measured[k]
                self.claw_cmd[k] = 0.0
                self._sub('close', t)
                return
            if not self._moving(t):
                self.reached, self.blocked = 0.0, 0
                self.reach_start = self.feet[k].copy()
                self.lags = []
                self.lag_start = None
                self.err0 = {j: (self.feet[j] - self.measured[j]).copy() for j in self.held}
                self._sub('press', t)
        elif self.sub == 'press':
            lag = float((self.feet[k] - self.measured[k]) @ self.direction)
            self.lags.append((t, lag))
            while self.lags and self.lags[0][0] < t - p.block_window:
                self.lags.pop(0)
            self.blocked = self.blocked + 1 if (self._blocked(lag) or self._pushed(k)) else 0
            if self.blocked >= p.contact_frames or self.reached >= self._depth():
                self.claw_cmd[k] = 0.0
                self._sub('close', t)
                return
            self.reached += p.reach_speed * self.dt
            self.feet[k] = self._inside_limits(self.reach_start + self.direction * self.reached)
        elif self.sub == 'close':
            if gripping[k]:
                self._gripped(t, gripping)
            elif tripped[k] or t - self.t_sub > p.close_timeout:
                self.tries += 1
                if self.tries >= p.max_tries:
                    why = 'claw shut on nothing' if tripped[k] else 'no grip within close_timeout'
                    self._fail(t, f'LEG{k + 1}: {why} after {self.tries} tries', gripping)
                    return
                self.claw_cmd[k] = p.claw_open
                self.t_stage = t                   # the stage timeout is per try
                to = self.feet.copy()
                to[k] = self.lift_point
                if self.stage == 'reach LEG1':
                    # the nose rests on the two front feet: with the first one lifted the other alone holds it up,
                    # and the body may pitch down below what a claw can hook (40 to 32 degrees in the sim): for
                    # the next tries that one presses further down (eased again once the first claw grips)
                    to[1] = feet_of([BRACE], self.g)[0]
                self._start_move(t, to, p.swing_time / 2.0, 'lift')

    def _depth(self) -> float:
        """How far the current try's press goes on at most: the first point's depth, ``reach_depth`` for the others."""
        return getattr(self, 'depth', self.p.reach_depth) if self.tries % len(self.points) == 0 else self.p.reach_depth

    def _inside_limits(self, foot) -> np.ndarray:
        """A reaching foot's target (hip frame) with every joint angle kept ``reach_margin`` inside its limits:
        a joint driven against its end stop holds the foot back as the surface would, and the lag judgement
        would take the stop for the surface. A target beyond the leg's reach is drawn in along the line to jk2 to
        ``REACH_FRACTION`` of its length (the leg stretched, not out of reach)."""
        foot = np.asarray(foot, float)
        g = self.g
        heading = math.atan2(float(foot[0]), float(foot[1]))
        jk2 = np.array([g.a1 * math.sin(heading), g.a1 * math.cos(heading), 0.0])
        span = float(np.linalg.norm(foot - jk2))
        longest = REACH_FRACTION * (g.a2 + g.a3)
        if span > longest:
            foot = jk2 + (foot - jk2) * (longest / span)
        try:
            q = np.array([float(v) for v in inverse(foot[0], foot[1], foot[2], self.g)])
        except ValueError:
            return foot
        m = self.p.reach_margin
        qc = np.array([min(max(q[j], lo + m), hi - m) for j, (lo, hi) in enumerate(JOINT_LIMITS)])
        if np.allclose(qc, q):
            return foot
        return feet_of([qc], self.g)[0]

    def _tolerated(self, lost, t: float, gripping):
        """The lost claws that stop the sequence (all of them here; the dismount lets some go)."""
        return lost

    def _pushed(self, k: int, limit: float | None = None) -> bool:
        """Leg k's move pushes the body: a gripped foot's tracking error has changed by ``limit``
        (``strain_limit``) since the move began."""
        limit = self.p.strain_limit if limit is None else limit
        return any(float(np.linalg.norm(self.feet[j] - self.measured[j] - e)) > limit
                   for j, e in self.err0.items() if j != k)

    def _blocked(self, lag: float) -> bool:
        """The reaching foot is held back by the surface: its lag grows nearly as fast as the reference
        moves on (a least-squares slope over ``block_window``) and has grown ``contact_depth`` since the
        press began."""
        p = self.p
        if len(self.lags) < 3 or self.lags[-1][0] - self.lags[0][0] < 0.8 * p.block_window:
            return False
        ts = np.array([x[0] for x in self.lags])
        ls = np.array([x[1] for x in self.lags])
        ts = ts - ts.mean()
        slope = float(ts @ (ls - ls.mean()) / max(float(ts @ ts), 1e-12))
        if not hasattr(self, 'lag_start') or self.lag_start is None:
            self.lag_start = float(ls[:3].mean())
        return slope >= p.block_rate * p.reach_speed and lag - self.lag_start > p.contact_depth

    def _gripped(self, t: float, gripping):
        k = self.leg
        self.feet[k] = self.measured[k]       # a gripped foot's reference is where it really is
        self.held.add(k)
        self.log.append((t, f'LEG{k + 1} gripping'))
        st = self.stage
        if st == 'reach LEG1':
            to = self.feet.copy()
            to[0] = self.feet[0] + (feet_of([PULL], self.g)[0] - feet_of([FRONT_REACH], self.g)[0])
            to[1] = feet_of([REAR_UP_FRONT], self.g)[0]   # the gripped claw holds the nose now: the brace eases
            self._enter('pull', t)
            self._start_move(t, to, self.p.pull_time)
        elif st == 'reach LEG2':
            to = self.feet.copy()
            to[:2, 0] -= self.p.pull_up
            self._enter('pull_up', t)
            self._start_move(t, to, self.p.pull_up_time)
        elif st == 'reach LEG3':
            self._begin_rear_reach(3, t, self.measured[2].copy())   # the mirror image of the gripped rear foot
        elif st == 'restep LEG1':
            self._restep(1, t, gripping)
        elif st.startswith('settle'):
            self._settle(k + 1, t, gripping)
        else:                                  # reach LEG4, restep LEG2: four claws grip
            self._begin_straighten(t, gripping)

    def _surface_plane(self):
        """The plane through the four gripped feet (body frame): centroid, normal (towards the body),
        and the body's heading projected onto it."""
        f = hip_to_body(self.measured, self.g)
        c = f.mean(axis=0)
        n = np.linalg.svd(f - c)[2][2]
        if n @ (-c) < 0.0:
            n = -n                                   # the normal points from the surface to the body
        x = np.array([1.0, 0.0, 0.0]) - n[0] * n     # keep the heading: body x projected onto the plane
        return f, c, n, x / np.linalg.norm(x)

    def _step_to(self, k: int, t: float, target, gripping, name: str):
        """Leg k steps to ``target`` (body frame, on the surface plane): its claw opens (only while the three
        others grip), the foot lifts off along the plane's normal, goes over, and reaches into the surface."""
        if sum(1 for j in range(4) if j != k and gripping[j]) < 3:
            self._fail(t, f'LEG{k + 1} cannot step: fewer than three other claws grip', gripping)
            return
        f, _c, n, _x = self._surface_plane()
        side = np.array([1.0, -1.0, 1.0, -1.0])[k]
        point = body_to_hip(np.tile(target + n * 0.01, (4, 1)), self.g)[k]
        lift = body_to_hip(np.tile((f[k] + target) / 2.0 + n * 0.03, (4, 1)), self.g)[k]
        self._begin_reach(k, t, point, lift=lift, direction=-n * np.array([1.0, side, 1.0]), name=name)

    def _restep(self, k: int, t: float, gripping):
        """Front leg k steps ``self.step_up`` further up the surface plane; the second front leg aims at the
        mirror image of where the first one gripped (measured), so the front feet end level."""
        f, _c, _n, x = self._surface_plane()
        target = f[k] + x * self.step_up if k == 0 else f[0] * np.array([1.0, -1.0, 1.0])
        self._step_to(k, t, target, gripping, 'restep')

    def _settle(self, k: int, t: float, gripping):
        """Body parallel to the surface: each leg in turn to its neutral point (beside its hip, ``lateral``
        outward, on the surface plane): the posture the climbing gait starts from. A foot already within
        ``settle_tolerance`` of it stays."""
        while k < 4:
            f, c, n, _x = self._surface_plane()
            p0 = hip_to_body(np.tile([0.0, self.p.lateral, 0.0], (4, 1)), self.g)[k]
            target = p0 - float((p0 - c) @ n) * n
            if np.linalg.norm(target - f[k]) > self.p.settle_tolerance:
                self._step_to(k, t, target, gripping, 'settle')
                return
            k += 1
        self._begin_standoff(t)

    def _begin_standoff(self, t: float):
        """Four feet gripping in the climbing posture: the body moves along the surface normal (one rigid
        translation) to ``hug`` above the foot centres, as far as the joint limits allow."""
        f, _c, n, _x = self._surface_plane()
        d = float(np.mean(-(f @ n))) - self.p.hug      # how much further off the surface than hug the body is
        to = None
        for frac in (1.0, 0.75, 0.5, 0.25):
            cand = body_to_hip(f + n * d * frac, self.g)
            try:
                q = self._ik(cand)
            except ValueError:
                continue
            if all(np.all((q[:, j] >= lo) & (q[:, j] <= hi)) for j, (lo, hi) in enumerate(JOINT_LIMITS)):
                to = cand
                break
        self._enter('standoff', t)
        if to is None or abs(d) < 0.002:
            self._finish(t)
            return
        self._start_move(t, to, max(0.5, abs(d) / self.p.standoff_speed))

    def _finish(self, t: float):
        self.state = 'done'
        self.stage = 'done'
        self.log.append((t, 'mounted: four claws gripping, body parallel to the surface'))

    def _plan_straighten(self, f, c, n, x) -> bool:
        """A rigid move of the body to lie parallel to the plane ``hug`` above the foot centres, its rear
        edge (which rests on the ground) on a straight line to ``clearance`` above the ground; the ground
        is taken perpendicular to the surface (a wall, a trunk). The body is raised further along the
        surface when that keeps every joint within its limits on the whole path. False: no such path."""
        R = np.column_stack([x, np.cross(n, x), n])  # target body axes in the current body frame
        self.body_feet = f
        self.target_rot = _log(R)
        self.ground_up = x
        for hug in np.arange(self.p.hug, self.p.hug_max + 1e-9, 0.01):
            o = c + n * hug
            rise = float((o + R @ REAR_EDGE - REAR_EDGE) @ x)
            base = max(0.0, self.p.clearance - rise)
            for extra in np.arange(0.0, self.p.max_raise + 1e-9, 0.01):
                self.target_origin = o + x * (base + extra)
                if self._path_within_limits():
                    return True
        return False

    def _begin_straighten(self, t: float, gripping):
        """Four claws grip: straighten now if a path exists; otherwise the front feet first step up the
        surface (one at a time, the three others gripping) by the least of ``step_ups`` that makes one,
        and again from where they landed (at most ``step_rounds`` times)."""
        f, c, n, x = self._surface_plane()
        if self._plan_straighten(f, c, n, x):
            self._enter('straighten', t)
            self.relief = np.zeros((4, 3))
            return
        self.rounds = getattr(self, 'rounds', 0) + 1 if self.stage.startswith('restep') else 1
        if self.rounds <= self.p.step_rounds:
            for step in self.p.step_ups:
                g = f.copy()
                g[:2] += x * step
                if self._plan_straighten(g, g.mean(axis=0), n, x):
                    self.step_up = step
                    self._restep(0, t, gripping)
                    return
        self._fail(t, f'no path to the climbing posture within the joint limits (front feet stepped up to '
                   f'{max(self.p.step_ups):g} m, {self.rounds - 1} times, body raised up to {self.p.max_raise:g} m)',
                   gripping)

    def _path_pose(self, s: float):
        """(R, o): the body frame at path fraction s in the frame it started from."""
        R = _exp(self.target_rot * s)
        end = self.target_origin + _exp(self.target_rot) @ REAR_EDGE
        return R, REAR_EDGE + (end - REAR_EDGE) * s - R @ REAR_EDGE

    def _path_feet(self, s: float) -> np.ndarray:
        R, o = self._path_pose(s)
        return body_to_hip((self.body_feet - o) @ R, self.g)

    def _low_points(self, s: float, q) -> np.ndarray:
        """Heights above the ground (taken through the rear edge's start, normal along the surface) of the
        body's rear edge and the rear knees (jk3, where the thigh ends) at path fraction s."""
        R, o = self._path_pose(s)
        g = self.g
        r = g.a1 + g.a2 * np.cos(q[2:, 1])
        knees = hip_to_body(np.vstack([np.zeros((2, 3)), np.column_stack([r * np.sin(q[2:, 0]), r * np.cos(q[2:, 0]),
                                                                          g.a2 * np.sin(q[2:, 1])])]), g)[2:]
        pts = np.vstack([REAR_EDGE, knees]) @ R.T + o
        return (pts - self._ground_point()) @ self.ground_up - np.array([0.0, KNEE_HALF, KNEE_HALF])

    def _ground_point(self) -> np.ndarray:
        """A point on the ground (start frame): the mount's rear edge rests on it when the path begins."""
        return REAR_EDGE

    def _lowest(self, start) -> np.ndarray:
        """How low the rear edge and knees may go on the path: ``clearance``, or where they start when lower."""
        return np.minimum(start, self.p.clearance) - 0.002

    def _path_within_limits(self) -> bool:
        """Every joint within its limits (less ``limit_margin``) on the whole path, and the rear edge and rear
        knees never lower than ``_lowest`` (``clearance`` above the ground, or where they start when lower)."""
        m = self.p.limit_margin
        start = q0 = None
        for s in np.linspace(0.0, 1.0, 21):
            try:
                q = self._ik(self._path_feet(float(s)))
            except ValueError:
                return False
            q0 = q if q0 is None else q0
            for j, (lo, hi) in enumerate(JOINT_LIMITS):
                # within the margin, or no further out than where the joint starts
                if np.any(q[:, j] < np.minimum(lo + m, q0[:, j])) or np.any(q[:, j] > np.maximum(hi - m, q0[:, j])):
                    return False
            h = self._low_points(float(s), q)
            start = h if start is None else start
            if np.any(h < self._lowest(start)):
                return False
        return True

    def _straighten(self, t: float, gripping):
        self._path_motion(t)
        if t - self.t_sub >= self.p.straighten_time + self.p.settle_time:
            self._settle(0, t, gripping)

    def _path_motion(self, t: float):
        """The feet along the planned path of the body (``straighten_time``), giving way to strain."""
        # the body's rear lower edge, which rests on the ground, moves on a straight line to where it ends,
        # so it never digs into the ground on the way (a rotation about the body centre would press it in)
        s = _smooth((t - self.t_sub) / max(self.p.straighten_time, 1e-6))
        if self.p.strain_relief > 0.0 and self.dt > 0.0:
            # what no rigid motion explains in the gripped feet's tracking errors is the legs pulling against
            # each other through the bark: their references give way to it (as the climbing gait's do)
            e = strain(hip_to_body(self.feet, self.g), hip_to_body(self.measured, self.g), [True] * 4)
            self.relief += min(1.0, self.dt / self.p.strain_relief) * e
        self.feet = body_to_hip(hip_to_body(self._path_feet(s), self.g) + self.relief, self.g)

    def abort(self, t: float, why: str):
        """Stop here: the posture held, every claw closed."""
        if self.state == 'running':
            self._fail(t, why, self.last_gripping)

    def status(self) -> str:
        if self.state == 'running':
            return f'mounting: {self.stage} ({self.sub})'
        if self.state == 'failed':
            return self.report
        return 'mounted' if self.state == 'done' else 'idle'
