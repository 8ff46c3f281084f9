"""Dismounting: from the climbing posture at the foot of the bark surface back onto the ground (ROS-free).

The mount sequence (``mounting``) run backwards, with the ground found by touch instead of assumed:

1. ``probe LEG3``: a rear claw opens (the three others grip), its foot lifts ``probe_standoff`` off the
   surface and goes down along it at ``reach_speed`` until the joint sensors show it blocked (the same lag
   judgement as a mount's reach): that is the ground. None within ``probe_depth``: the sequence stops
   (the foot back on the bark, claws closed) with the report to descend further first.
2. The plan: the pitched posture the mount passes through after its pull-up (front feet drawn back by
   ``pull_up`` from the ``PULL`` posture, rear feet at ``REAR_REACH``; the rear edge of the body on the
   ground) is turned into foot places on the surface (the mount's straighten plan, front and rear feet
   shifted up or down the surface until a path exists), placed on the measured surface plane at the
   probed ground. A rigid path of the body from where it is to that posture (rotation interpolated, the
   rear edge on a straight line down to the ground) keeps every joint within its limits and the rear
   edge and knees above the ground, or the sequence stops and says so.
3. ``step LEGk``: each foot in turn (the probing foot first, three claws gripping) steps to its place; a
   claw that shuts on nothing tries again at its place reaching further in (the mount's reach retries,
   ``max_tries`` in all; a search beside the place, 1.5 cm up and down the surface, was measured worse).
4. ``tilt``: four claws gripping, the body moves along the path (the feet give way to strain as in the
   mount's straighten): it pitches back from the surface until its rear edge rests on the ground.
5. ``release LEG3``, ``release LEG4``: the rear claws open one at a time and the rear legs lift into the
   mount's reared posture (``REAR_UP_REAR``); the body rests on its rear edge and hangs from the front claws.
6. ``push_off``: the front feet push the body off the wall. With the imu (the controller's
   ``observe_imu``: the body's pitch, and the wall's direction as the heading made horizontal) the body
   turns nose down about its rear edge towards ``PUSH_TARGET`` and moves back along the ground until the
   rear edge is ``BODY.x + WALL_CLEARANCE`` from the wall (measured from the gripping front feet), as far
   as the front legs reach; the push is planned again from the measured posture until the imu shows the
   body at most ``RELEASE_PITCH`` from level with the rear edge clear of the wall, or the sequence stops
   after ``PUSH_ROUNDS`` (the front claws holding, claws closed); a front claw that lets go once the body
   is that low and clear is released early (it opens and leaves first). Without an imu: ``pull_up`` along the
   body (the mount's pull-up reversed), released whatever the pitch. Released higher, the front feet
   reaching down press the wall instead of the ground and lever the body up onto its rear edge.
7. ``release LEG2``, ``release LEG1``: the front claws open one at a time, each foot leaving the wall
   along its normal and reaching down to the ground in the reared posture (``REAR_UP_FRONT``).
8. ``sit``: every joint to the standing pose (all zero), then the claws close (they stay open from
   their release on: shut near the bark they would hook it again); with the imu only when the body is
   within ``LEVEL_PITCH`` of level, else the sequence stops there with the claws left open. A claw
   judged gripping after they close means the body did not come away from the surface, and the
   sequence stops and says so. Without an imu the joint sensors cannot tell a body standing level from
   one left leaning on its rear edge; Mission Control counts the dismount done only when the imu shows
   the body level.

At least three claws grip until step 5; from there on the ground carries the body (as in a mount
before its third grip). A claw judged lost while it should hold stops the sequence, claws closed.
The ground is taken perpendicular to the surface (a wall, a trunk), as in the mount; the push-off takes
the ground level and the surface upright (its normal the body's heading made horizontal, by the imu).
"""

from __future__ import annotations

import numpy as np

from kamanbare_description.kinematics import LegGeometry
from kamanbare_description.model import BODY

from .climbing import body_to_hip, hip_to_body
from .mounting import (
    JOINT_LIMITS,
    PULL,
    REAR_EDGE,
    REAR_REACH,
    REAR_UP_FRONT,
    REAR_UP_REAR,
    Mounting,
    MountParams,
    _exp,
    _log,
    _smooth,
    feet_of,
)

SIDE = np.array([1.0, -1.0, 1.0, -1.0])     # +1 left legs (LEG1, LEG3), -1 right (the hip frames' y is outward)
STAND = np.zeros((4, 3))                     # the standing pose on the ground: every joint zero
# what the sequence can tell from its joint sensors: that it ran to its end; whether the body then stands
# level is the imu's to say (Mission Control checks it before it counts the dismount done)
DONE = 'dismounted: sequence complete (standing pose, claws closed)'
# the push-off with the imu (the body's pitch against the horizontal, and the wall's direction from it):
RELEASE_PITCH = 35.0     # deg: the front claws open only with the body pitched at most this. Above it the front
#                          feet, reaching down into the reared posture (REAR_UP_FRONT), press the wall rather than
#                          the ground and lever the nose up (seed 1 in the sim: from 60 to 90 degrees, the body
#                          then stood on its rear edge); the mount's own reared posture is about 43 degrees
PUSH_TARGET = 30.0       # deg: the push-off aims at this pitch (some margin below RELEASE_PITCH)
WALL_CLEARANCE = 0.02    # m: ... and the rear edge BODY.x plus this from the wall, so the body can come down level
#                          without its nose meeting the wall
PUSH_ROUNDS = 3          # push-offs tried (each from the measured posture and imu) before the sequence stops
PUSH_SPEED = 0.03        # m/s: the rear edge's speed along the ground while the front feet push the body back
LEVEL_PITCH = 20.0       # deg: sat down, the claws close only with the body this near level (imu; Mission
#                          Control's dismount_max_tilt_deg is 20 too)
IMU_TAU = 0.2            # s: time constant of the imu's low-pass (the body's own shaking averaged out)


def _hip_dir(k: int, d_body) -> np.ndarray:
    """A direction in base_link as seen in leg k's hip frame (its y axis points outward)."""
    return np.asarray(d_body, float) * np.array([1.0, SIDE[k], 1.0])


class Dismounting(Mounting):
    """The dismount sequence; the interface of :class:`Mounting` (``start``, ``update``, ``state``,
    ``report``, ``status``, ``abort``, ``claw_cmd``)."""

    kind = 'dismount'
    STAGES = ('probe LEG3', 'step LEG3', 'step LEG4', 'step LEG1', 'step LEG2', 'tilt', 'release LEG3',
              'release LEG4', 'push_off', 'release LEG2', 'release LEG1', 'sit')
    STEP_ORDER = (2, 3, 0, 1)

    def __init__(self, params: MountParams | None = None, geometry: LegGeometry | None = None):
        super().__init__(params, geometry)
        self.ground = None          # base_link point on the ground (probed)
        self.ground_up = None       # the ground's normal (up the surface)
        self.accel = None           # the imu's specific force (base_link), low-passed; None: no imu fed
        self.t_accel = None
        self.pushes = 0
        self.early = None           # a front claw that let go in the push-off, its release come early
        self.front_queue = []       # the front legs still to release, in order

    # -- the imu -----------------------------------------------------------------------------------
    def observe_imu(self, t: float, accel) -> None:
        """The body imu's specific force in base_link (at rest gravity's reaction: it points up), low-passed
        with ``IMU_TAU``."""
        a = np.asarray(accel, float)
        if self.accel is None or self.t_accel is None:
            self.accel = a.copy()
        else:
            self.accel = self.accel + min(1.0, max(0.0, t - self.t_accel) / IMU_TAU) * (a - self.accel)
        self.t_accel = t

    def up(self):
        """The upward vertical in base_link (the imu), or None without an imu."""
        if self.accel is None:
            return None
        return self.accel / max(float(np.linalg.norm(self.accel)), 1e-9)

    def pitch(self):
        """The body's x axis against the horizontal [deg] (the imu; nose up positive), or None."""
        u = self.up()
        return None if u is None else float(np.degrees(np.arcsin(np.clip(u[0], -1.0, 1.0))))

    def _fail(self, t: float, why: str, gripping):
        super()._fail(t, why, gripping)
        n = int(sum(bool(x) for x in gripping))
        self.report = f'dismount stopped at {self.stage}: {why}; claws closed, {n} gripping'
        self.log[-1] = (t, self.report)

    def _tolerated(self, lost, t: float, gripping):
        """While the rear claws are being released (the body's rear edge on the ground, both front claws
        gripping), the other rear claw letting go early is that claw's release come early: it is logged and
        the sequence goes on; any other loss stops it."""
        if self.stage == 'release LEG3' and gripping[0] and gripping[1]:
            for j in [j for j in lost if j == 3]:
                self.held.discard(j)
                self.log.append((t, f'LEG{j + 1} let go early while LEG3 was released (front claws holding)'))
            return [j for j in lost if j != 3]
        if self.stage == 'push_off' and self.up() is not None and self.early is None:
            # a front claw letting go once the body is low enough and clear of the wall is that claw's
            # release come early: it opens and leaves the wall first, then the other one
            _up, _away, theta, dist = self._wall_frame()
            if np.degrees(theta) <= RELEASE_PITCH and dist >= BODY.x + WALL_CLEARANCE - 0.01:
                front = [j for j in lost if j in (0, 1)]
                if front:
                    self.early = front[0]
                    self.held.discard(self.early)
                    self.log.append((t, f'LEG{self.early + 1} let go early in the push-off (pitch '
                                        f'{np.degrees(theta):.0f} deg, rear edge {dist * 1000:.0f} mm from the wall)'))
                    return [j for j in lost if j != self.early]
        return lost

    # -- start: the ground probe ---------------------------------------------------------------
    def start(self, t: float, positions, gripping=(True,) * 4) -> None:
        pos = np.asarray(positions, float)
        self.measured = feet_of(np.column_stack([pos[0::4], pos[1::4], pos[2::4]]), self.g)
        self.feet = self.measured.copy()
        self.move_from = self.feet.copy()
        self.claw_cmd[:] = 0.0
        self.held = {j for j in range(4) if gripping[j]}
        self.state = 'running'
        self.report = ''
        self.t_last = t
        self.stage = 'probe LEG3'
        if len(self.held) < 4:
            self._fail(t, f'dismount starts from four gripping claws, {len(self.held)} grip', gripping)
            return
        self._begin_probe(t)

    def _begin_probe(self, t: float):
        k = 2
        f, _c, n, x = self._surface_plane()
        self.plane = (n, x)
        self.leg = k
        self.held.discard(k)
        self.claw_cmd[k] = self.p.claw_open
        self._enter(f'probe LEG{k + 1}', t, 'lift')
        start = body_to_hip(np.tile(f[k] + n * self.p.probe_standoff, (4, 1)), self.g)[k]
        to = self.feet.copy()
        to[k] = start
        self.direction = _hip_dir(k, -x)
        self._start_move(t, to, self.p.swing_time / 2.0, 'lift')

    def _probe(self, t: float, gripping):
        p, k = self.p, self.leg
        if self.sub == 'lift':
            if not self._moving(t):
                self.reached = 0.0
                self.blocked = 0
                self.reach_start = self.feet[k].copy()
                self.lags, self.lag_start = [], None
                self.err0 = {j: (self.feet[j] - self.measured[j]).copy() for j in self.held}
                self._sub('press', t)
            return
        lag = float((self.feet[k] - self.measured[k]) @ self.direction)
        self.lags.append((t, lag))
        while self.lags and self.lags[0][0] < t - p.block_window:
            self.lags.pop(0)
        self.blocked = self.blocked + 1 if self._blocked(lag) else 0
        if self.blocked >= p.contact_frames:
            n, x = self.plane
            foot = hip_to_body(self.measured, self.g)[k]
            self.ground = foot - x * self.g.foot_radius
            self.ground_up = x
            self.log.append((t, f'ground found {float((self.ground - REAR_EDGE) @ x) * 1000:.0f} mm below the '
                                f'rear edge'))
            if not self._plan(t, gripping):
                return
            self._next_step(0, t, gripping)
            return
        if self.reached >= p.probe_depth:
            self.ground = None
            self._fail(t, f'no ground within {p.probe_depth:g} m below the rear feet: descend further first',
                       gripping)
            # the probing foot goes back onto the bark; the claw closes there
            self.feet[k] = self.reach_start - _hip_dir(k, self.plane[0]) * self.p.probe_standoff
            return
        self.reached += p.reach_speed * self.dt
        self.feet[k] = self.reach_start + self.direction * self.reached

    # -- the plan -------------------------------------------------------------------------------
    def _pitched_feet(self, lateral: float | None = None, forward: float = 0.0):
        """Hip-frame feet of the mount's pitched posture after its pull-up (front, front, rear, rear); the
        front feet ``lateral`` outward from their hips (default: as in the mount) and ``forward`` further."""
        front = feet_of([PULL], self.g)[0] - np.array([self.p.pull_up - forward, 0.0, 0.0])
        if lateral is not None:
            front[1] = lateral
        rear = np.array(REAR_REACH, float)
        return np.array([front, front, rear, rear])

    def _plan(self, t: float, gripping) -> bool:
        """Foot places on the surface and the path of the body to the pitched posture (``target_rot``,
        ``target_origin`` in the current base_link, ``body_feet`` the foot places)."""
        f, c, n, x = self._surface_plane()
        planner = Mounting(self.p, self.g)
        # the widest front stance first (the climbing posture's ``lateral``: a front leg stepping leaves the
        # other front claw the longest lever against the body's weight), then the mount's own. The front
        # feet keep the mount's place along the leg (PULL less pull_up): that sets how far the body tilts
        # back from the surface (32.5 degrees; with the front feet 4 cm further forward it is 19, and in the
        # sim the body then stood up on its rear edge when the front claws let go, seeds 1 and 4)
        mount_lateral = float(feet_of([PULL], self.g)[0][1])
        for lateral, front_up, rear_up in (
                (lat, fu, ru) for lat in (self.p.lateral, (self.p.lateral + mount_lateral) / 2.0, mount_lateral)
                for fu in np.arange(0.0, 0.141, 0.01) for ru in (0.0, 0.02, -0.02, 0.04, -0.04)):
            planner.measured = self._pitched_feet(lateral)
            fp, _cp, n_p, x_p = planner._surface_plane()
            gp = fp.copy()
            gp[:2] += x_p * front_up
            gp[2:] += x_p * rear_up
            if not planner._plan_straighten(gp, gp.mean(axis=0), n_p, x_p):
                continue
            # the plan's parallel pose Q (in the pitched frame P): R_q, o_q; P in Q's coordinates
            R_q = _exp(planner.target_rot)
            o_q = planner.target_origin
            feet_q = (gp - o_q) @ R_q
            rear_q = (REAR_EDGE - o_q) @ R_q         # P's rear edge (on the ground) in Q
            # Q placed on the current frame: its surface plane on the measured one, its ground on the probed
            shift = n * (float(c @ n) - float(feet_q.mean(axis=0) @ np.array([0.0, 0.0, 1.0])))
            shift = shift + x * float((self.ground - (rear_q + shift)) @ x)
            feet_c = feet_q + shift
            R_pc = R_q.T                              # P's axes in the current frame
            origin_p = (np.zeros(3) - o_q) @ R_q + shift
            self.body_feet = feet_c
            self.target_rot = _log(R_pc)
            self.target_origin = origin_p
            if self._path_within_limits() and self._targets_within_limits(feet_c):
                self.places = feet_c
                self.log.append((t, f'dismount plan: front feet {lateral:.3f} m outward, {front_up:.2f} m up, '
                                    f'rear {rear_up:+.2f} m'))
                return True
        self._fail(t, 'no path to the reared posture within the joint limits from here (the foot places '
                   'searched up and down the surface)', gripping)
        return False

    def _targets_within_limits(self, feet_c) -> bool:
        try:
            q = self._ik(body_to_hip(feet_c, self.g))
        except ValueError:
            return False
        m = self.p.limit_margin
        return all(np.all((q[:, j] >= lo + m) & (q[:, j] <= hi - m)) for j, (lo, hi) in enumerate(JOINT_LIMITS))

    def _ground_point(self) -> np.ndarray:
        return self.ground                    # probed: the rear edge starts above it

    def _lowest(self, start) -> np.ndarray:
        return np.full_like(start, -0.002)    # down onto the ground, never into it

    # -- the steps -----------------------------------------------------------------------------
    def _next_step(self, i: int, t: float, gripping):
        here = hip_to_body(self.measured, self.g)
        while i < len(self.STEP_ORDER):
            k = self.STEP_ORDER[i]
            # the probing foot always steps (it hangs off the surface); the others only when off their place
            if k == 2 or np.linalg.norm(self.places[k] - here[k]) > self.p.settle_tolerance / 2.0:
                self.step_index = i
                self._step_place(k, t, gripping)
                return
            i += 1
        self._begin_tilt(t)

    def _step_place(self, k: int, t: float, gripping):
        if sum(1 for j in range(4) if j != k and gripping[j]) < 3:
            self._fail(t, f'LEG{k + 1} cannot step: fewer than three other claws grip', gripping)
            return
        n = self.plane[0]
        target = self.places[k]
        here = hip_to_body(self.measured, self.g)[k]
        point = body_to_hip(np.tile(target + n * 0.01, (4, 1)), self.g)[k]
        lift = body_to_hip(np.tile((here + target) / 2.0 + n * 0.03, (4, 1)), self.g)[k]
        self._begin_reach(k, t, point, lift=lift, direction=_hip_dir(k, -n), name='step')

    def _gripped(self, t: float, gripping):
        k = self.leg
        self.feet[k] = self.measured[k]
        self.held.add(k)
        self.log.append((t, f'LEG{k + 1} gripping'))
        self._next_step(self.step_index + 1, t, gripping)

    def _begin_tilt(self, t: float):
        # the path from where the body is now (the feet may have landed a little off their places)
        self.body_feet = hip_to_body(self.measured, self.g)
        self.feet = self.measured.copy()
        self._enter('tilt', t)
        self.relief = np.zeros((4, 3))
        # the surface's normal in the body frame once tilted (the releasing feet leave along it)
        self.plane_after = _exp(self.target_rot).T @ self.plane[0]

    # -- after the tilt: the mount backwards ---------------------------------------------------
    def _release(self, k: int, t: float, posture, name: str = 'release'):
        self.leg = k
        self.held.discard(k)
        self.claw_cmd[k] = self.p.claw_open
        self._enter(f'{name} LEG{k + 1}', t, 'lift')
        to = self.feet.copy()
        # off the surface first (along its normal: from the imu, the heading made horizontal, when there is
        # one; else as planned), then into the posture
        away = self._wall_frame()[1] if self.up() is not None else self.plane_after
        to[k] = self.feet[k] + _hip_dir(k, away) * 0.03
        self.release_to = feet_of([posture], self.g)[0]
        self._start_move(t, to, self.p.swing_time / 2.0, 'lift')

    def _releasing(self, t: float, after):
        k = self.leg
        if self.sub == 'lift':
            if not self._moving(t):
                to = self.feet.copy()
                to[k] = self.release_to
                self._start_move(t, to, self.p.swing_time, 'swing')
        elif not self._moving(t):
            # the claw stays open: shut near the bark it would hook it again; it closes once the robot sits
            after(t)

    def _step(self, t: float, gripping, tripped):
        st = self.stage
        if st.startswith('probe'):
            self._probe(t, gripping)
        elif st.startswith('step'):
            self._reach(t, gripping, tripped)
        elif st == 'tilt':
            self._tilt(t, gripping)
        elif st == 'release LEG3':
            self._releasing(t, lambda t: self._release(3, t, REAR_UP_REAR))
        elif st == 'release LEG4':
            self._releasing(t, self._begin_push_off)
        elif st == 'push_off':
            self._pushing(t, gripping)
        elif st in ('release LEG2', 'release LEG1'):
            self._releasing(t, self._next_front)
        elif st == 'sit':
            if self.sub == 'move' and not self._moving(t):
                pitch = self.pitch()
                if pitch is not None and abs(pitch) > LEVEL_PITCH:
                    # the body leans (on its rear edge, against the wall): the feet may be at the bark, where
                    # closing claws would hook it again; they stay open
                    self.state = 'failed'
                    self.report = (f'dismount stopped at sit: the body is {abs(pitch):.0f} deg from level (imu, at '
                                   f'most {LEVEL_PITCH:g}); claws left open (near the bark they would hook it again)')
                    self.log.append((t, self.report))
                    return
                self.claw_cmd[:] = 0.0          # sitting, the feet are off the bark: the claws close
                self._sub('close', t)
            elif self.sub == 'close' and t - self.t_sub >= self.p.close_timeout:
                held = [f'LEG{j + 1}' for j in range(4) if gripping[j]]
                if held:
                    # a claw that closes on bark again: the body did not come away from the surface
                    self._fail(t, f'{" ".join(held)} still on the bark when the claws closed (the body did not '
                                  f'come away from the surface)', gripping)
                    return
                self.state = 'done'
                self.stage = 'done'
                self.log.append((t, DONE))

    def _tilt(self, t: float, gripping):
        self._path_motion(t)
        if t - self.t_sub >= self.p.straighten_time + self.p.settle_time:
            self._release(2, t, REAR_UP_REAR)

    def _begin_push_off(self, t: float):
        """The front feet push the body back. With the imu: a rigid move of the body about its rear edge (nose
        down, towards ``PUSH_TARGET``) and back along the ground, away from the wall (its direction: the body's
        heading made horizontal), until the rear edge is ``BODY.x + WALL_CLEARANCE`` from the wall (measured
        from the gripping front feet) where the front legs reach. Without an imu: ``pull_up`` along the body,
        or less where that would take a joint past its limits."""
        self._enter('push_off', t)
        self.pushes = 0
        if self.up() is None:
            for amount in np.linspace(self.p.pull_up, 0.0, 7):
                to = self.feet.copy()
                to[:2, 0] += amount
                if self._targets_within_limits(hip_to_body(to, self.g)):
                    break
            self.log.append((t, f'push_off {amount:.3f} m (no imu)'))
            self._start_move(t, to, self.p.pull_up_time)
            return
        self._push(t)

    def _wall_frame(self):
        """(up, away, pitch [rad], distance of the rear edge from the wall [m]) from the imu and the gripping
        front feet (their centres a foot radius off the wall)."""
        up = self.up()
        x = np.array([1.0, 0.0, 0.0])
        away = -(x - float(x @ up) * up)
        away /= max(float(np.linalg.norm(away)), 1e-9)
        front = hip_to_body(self.measured, self.g)[:2]
        dist = float(np.mean((REAR_EDGE - front) @ away)) + self.g.foot_radius
        return up, away, float(np.arcsin(np.clip(up[0], -1.0, 1.0))), dist

    def _push_feet(self, s: float) -> np.ndarray:
        """Hip-frame feet at fraction s of the push: the front feet stay where they grip, the rear legs keep
        their reared posture."""
        feet = self._path_feet(s)
        feet[2:] = self.rear_hold
        return feet

    def _push_ok(self) -> bool:
        m = self.p.limit_margin
        for s in np.linspace(0.0, 1.0, 11):
            try:
                q = self._ik(self._push_feet(float(s)))[:2]
            except ValueError:
                return False
            if not all(np.all((q[:, j] >= lo + m) & (q[:, j] <= hi - m)) for j, (lo, hi) in enumerate(JOINT_LIMITS)):
                return False
        return True

    def _push(self, t: float):
        """Plan and start one push from the measured posture and the imu: the widest nose-down turn (towards
        ``PUSH_TARGET``) with the rear edge moved back as far as the wall clearance needs, or the furthest
        back the front legs reach when they cannot reach that far."""
        up, away, theta, dist = self._wall_frame()
        need = max(0.0, BODY.x + WALL_CLEARANCE - dist)
        axis = np.cross(up, np.array([1.0, 0.0, 0.0]))
        axis /= max(float(np.linalg.norm(axis)), 1e-9)
        self.body_feet = hip_to_body(self.measured, self.g)
        self.rear_hold = self.feet[2:].copy()
        turn_max = max(0.0, theta - np.radians(PUSH_TARGET))
        turns = [a for a in np.linspace(turn_max, 0.0, 9)]
        backs = [b for b in np.arange(need, need + 0.041, 0.01)] + [b for b in np.arange(need - 0.01, -1e-9, -0.01)]
        self.pushes += 1
        for back in backs:
            for turn in turns:
                R = _exp(axis * turn)
                self.target_rot = axis * turn
                self.target_origin = REAR_EDGE + away * back - R @ REAR_EDGE
                if (turn > 1e-6 or back > 1e-6) and self._push_ok():
                    self.log.append((t, f'push_off {self.pushes}: pitch {np.degrees(theta):.0f} deg, rear edge '
                                        f'{dist * 1000:.0f} mm from the wall: turn {np.degrees(turn):.0f} deg, back '
                                        f'{back * 1000:.0f} mm'))
                    self._sub('push', t)
                    self.move_time = max(self.p.pull_up_time, back / PUSH_SPEED)
                    return
        self.target_rot, self.target_origin = np.zeros(3), np.zeros(3)
        self.log.append((t, f'push_off {self.pushes}: pitch {np.degrees(theta):.0f} deg, rear edge {dist * 1000:.0f} '
                            'mm from the wall: no push within the front legs\' reach'))
        self._sub('push', t)
        self.move_time = 0.0

    def _pushing(self, t: float, gripping):
        if self.sub == 'move':                    # without an imu: the fixed push
            if not self._moving(t):
                self._release_front(t)
            return
        if self.early is not None:
            self._release_front(t, first=self.early)
            return
        u = (t - self.t_sub) / max(self.move_time, 1e-6)
        self.feet = self._push_feet(_smooth(u))
        if t - self.t_sub < self.move_time + self.p.settle_time:
            return
        _up, _away, theta, dist = self._wall_frame()
        clear = dist >= BODY.x + WALL_CLEARANCE - 0.01
        if np.degrees(theta) <= RELEASE_PITCH and clear:
            self.log.append((t, f'push_off: pitch {np.degrees(theta):.0f} deg, rear edge {dist * 1000:.0f} mm from '
                                'the wall: the front claws open'))
            self._release_front(t)
        elif self.pushes < PUSH_ROUNDS and self.move_time > 0.0:
            self.t_stage = t                      # the stage timeout is per push
            self._push(t)
        else:
            self._fail(t, f'the body is still {np.degrees(theta):.0f} deg from level (at most {RELEASE_PITCH:g}) '
                          f'or its rear edge {dist * 1000:.0f} mm from the wall (at least '
                          f'{(BODY.x + WALL_CLEARANCE) * 1000:.0f}) after {self.pushes} push-offs: the front claws '
                          'keep holding', gripping)

    def _release_front(self, t: float, first: int = 1):
        """The front claws open one at a time, ``first`` (default LEG2) first."""
        self.front_queue = [first, 1 - first]
        self._next_front(t)

    def _next_front(self, t: float):
        if self.front_queue:
            self._release(self.front_queue.pop(0), t, REAR_UP_FRONT)
        else:
            self._begin_sit(t)

    def _begin_sit(self, t: float):
        self._enter('sit', t)
        self._start_move(t, feet_of(STAND, self.g), self.p.rear_up_time)

    def status(self) -> str:
        if self.state == 'running':
            return f'dismounting: {self.stage} ({self.sub})'
        if self.state == 'failed':
            return self.report
        return DONE if self.state == 'done' else 'idle'
