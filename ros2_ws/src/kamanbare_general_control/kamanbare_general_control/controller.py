"""General Control's logic without ROS: CPG on a clock, cmd_vel, standing, joint references.

``GeneralController.update(t)`` advances to time t [s] (ROS time in the node, sim time in offline
runs) and returns the joint references for that instant. The node (``general_control_node``) is
glue: parameters in, ``update`` on its timer, messages out. Offline runs (``kamanbare_bringup``'s
in-process loop) call the same object, so both behave alike.

Time: each update integrates the CPG over the elapsed time in steps no longer than
``integration_step``. Time going backwards resets the CPG to the gait's phase pattern; a gap longer
than ``max_catchup`` is skipped (not integrated) and counted. The gait's period and leg phases are
timed in the CPG's own base time (``sigma``: CPG time divided by the speed's time scale), which
stops while the CPG is held or the robot stands, so holds and stands never change the gait's timing.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from kamanbare_description.kinematics import LegGeometry, forward
from kamanbare_description.names import CHANNELS

from . import theory
from .climbing import (
    ClawCoordinator,
    ClawParams,
    FootPathParams,
    FootTracker,
    LegState,
    command_twist,
    fit_surface,
    foot_speed,
    hip_to_body,
    leg_phases,
    surface_offsets,
)
from .dismounting import Dismounting
from .legs import LegMappingParams, joint_references, stance_references
from .locomotion import Gait, LocomotionParams, command_to_gait
from .mounting import Mounting, MountParams
from .network import CpgConfig, QuadrupedCpg, cycle_period, gait_phases, start_state


@dataclass
class ControllerParams:
    integration_step: float = 0.001
    max_catchup: float = 0.1
    cmd_vel_timeout: float = 0.0      # 0: the last command holds
    stand_transition: float = 0.5     # s to blend into / out of the standing posture
    gain_filter: float = 0.3          # s, time constant of hip-gain changes (steering, speed)
    leg_mapping: str = 'paper'        # 'paper': hip = gain * H; 'foot': foot path + inverse kinematics
    surface: str = 'ground'           # 'ground': claws follow the phase; 'bark': claws grip, coordinated
    feedback: bool = True             # closed loop: claw sensors gate the CPG, stretch reflex on feed_i
    stretch_gain: float = 0.5         # feed_i per rad of hip tracking error (closed loop)
    speed_compensation: bool = True   # foot mapping: stance speed raised by the measured holds
    # PWM duty: an elevation motor working this much harder holds a foot on the surface (0: off; on a
    # trunk the swing's own drive transients read as contact)
    contact_drive: float = 0.0
    strain_limit: float = 0.003       # m: a gripped foot this far off its reference is being pushed or pulled
    contact_depth: float = 0.003      # m: a landed foot this far short of its reference into the surface is on it
    touch_press: float = 0.001        # m: a foot on the surface, claw closing, is held this far into it
    probe_height: float = 0.004       # m: within this of the fitted surface a reaching foot probes slowly
    probe_depth: float = 0.0012       # m: a probing foot this far short of its reference is on the surface
    arrive_tolerance: float = 0.0015  # m: a reaching foot this close to the fitted surface is on it
    # bark: the body moves only while both front (upper, climbing head-up) claws grip; while one of them
    # is off the bark the other alone carries the weight's moment, and body motion would add to its pull
    upper_hold: bool = True
    claw_close_rate: float = 0.0      # rad/s: fastest closing of a claw's reference on bark (0: at once)
    surface_from: str = 'filtered'    # the surface is fitted to the gripped feet's references plus their measured
    #                                   offset, low-passed ('filtered'), or to 'measured' or 'references' alone
    felt_depth: float = 1.0           # m: a landed foot its leg felt is held at most this much deeper than it is,
    #                                   toward a deeper fit (1 m: as deep as the fit; 0: where the leg felt it)
    fit_filter: float = 0.2           # s: time constant of the measured offset 'filtered' adds to the references
    start_on_ground: bool = False     # surface 'bark': the robot starts on the ground in front of it (mount first)

    def validate(self):
        if self.leg_mapping not in ('paper', 'foot'):
            raise ValueError(f"leg_mapping must be 'paper' or 'foot', got {self.leg_mapping!r}")
        if self.surface not in ('ground', 'bark'):
            raise ValueError(f"surface must be 'ground' or 'bark', got {self.surface!r}")
        if self.surface_from not in ('measured', 'references', 'filtered'):
            raise ValueError(f"surface_from must be 'measured', 'references' or 'filtered', got {self.surface_from!r}")
        if not (math.isfinite(self.felt_depth) and self.felt_depth >= 0.0):
            raise ValueError(f'felt_depth must be >= 0 m, got {self.felt_depth}')
        if not (math.isfinite(self.fit_filter) and self.fit_filter > 0.0):
            raise ValueError(f'fit_filter must be > 0 s, got {self.fit_filter}')
        if self.surface == 'bark' and self.leg_mapping != 'foot':
            raise ValueError("surface 'bark' needs leg_mapping 'foot': with the paper mapping gripped feet pull "
                             'against each other and the claws slip')
        if not (math.isfinite(self.stretch_gain) and self.stretch_gain >= 0.0):
            raise ValueError(f'stretch_gain must be >= 0, got {self.stretch_gain}')


@dataclass
class Output:
    names: tuple
    positions: np.ndarray
    h: np.ndarray
    hdot: np.ndarray
    lift: np.ndarray


@dataclass
class Event:
    level: str   # 'info' | 'warn' | 'error'
    text: str


class GeneralController:
    def __init__(self, config: CpgConfig, gait: str = 'walk', mapping: LegMappingParams | None = None,
                 loco: LocomotionParams | None = None, params: ControllerParams | None = None,
                 method: str = 'rk4', stand: bool = False, running: bool = True, feed=None,
                 foot: FootPathParams | None = None, claws: ClawParams | None = None,
                 geometry: LegGeometry | None = None):
        self.mapping = mapping or LegMappingParams()
        self.mapping.validate()
        self.loco = loco or LocomotionParams()
        self.p = params or ControllerParams()
        self.p.validate()
        self.foot = foot or FootPathParams()
        self.foot.validate()
        self.geometry = geometry or LegGeometry()
        self.claws = ClawCoordinator(claws)
        self.claws.p.validate()
        self.tracker = FootTracker(self.foot, self.geometry)
        self.claws.reach_check = self._search_reachable
        self.twist_target = np.zeros(6)   # foot mapping: body twist (v, w) the command asks for
        self.twist_now = np.zeros(6)      # the same, filtered (gain_filter)
        self.sigma = 0.0                  # the CPG's base time (CPG time / time scale)
        self.advance = 1.0                # fraction of recent time the gait advanced (foot mapping)
        self.hold_start = None
        self._reaching = np.zeros(4, bool)
        self._reach_z = np.zeros(4)
        self._fit_offset = None            # filtered measured-minus-reference offset of each foot (hip frame)
        self._fit_support = np.zeros(4, bool)
        self.efforts = None               # the motors' drive (PWM duty), when the host provides it
        self._reach_drive = np.zeros(4)
        self._reach_drive_set = np.zeros(4, bool)
        self._lag0 = [np.zeros(4) for _ in range(4)]   # per reaching leg: the others' lags when judging began
        self._lag_set = np.zeros(4, bool)
        self._claw_out = None             # claw references as sent (closing rate-limited)
        self.stall = ''                   # why the gait has not moved for stall_time (while commanded to)
        self.stalls = 0
        self.base_feed = np.zeros(8) if feed is None else np.asarray(feed, float)
        self.tau = 0.0                    # CPG time: stops while the CPG is held
        self.held = False                 # held by the claw coordination this tick
        self.hold_time = 0.0
        self.sensors = None               # (t, positions(16), velocities(16), switches(16))
        self.accel = None                 # (t, specific force (3,) in base_link): the body imu, when fed
        self.base_config = config
        self.time_scale = 1.0
        self.hip_target = np.full(4, self.mapping.hip_gain)
        self.hip_now = self.hip_target.copy()
        self.standing = stand
        self._names = CHANNELS
        self._last_hip_ref = np.zeros(4)
        self._last_pos = np.zeros(16)
        self._tau_feet = 0.0
        self._t_feet = None
        self.stand_level = 1.0 if stand else 0.0
        self.running = running
        self.cmd = (0.0, 0.0)
        self.last_cmd_time = None
        self.cmd_timed_out = False
        self.skipped_gaps = 0
        self.resets = 0
        self.events: list[Event] = []
        # 'ground' (standing or walking on the ground), 'mounting' (the mount sequence runs instead of the
        # gait), 'climbing' (the gait on bark); start_transition switches
        self.mode = 'climbing' if self.p.surface == 'bark' and not self.p.start_on_ground else 'ground'
        self.transition = None
        self.transition_outcome = None    # (kind, ok, message) once a sequence ends, until the host takes it
        self.dismount_pending = None      # time a dismount was asked for, until the robot stands with four grips
        self.dismount_wait = 10.0         # s: ... or until this long has passed (then it is refused with why)
        self.mount_report = ''            # how the last mount ended ('' before any)
        self.mount_params = MountParams()
        self.cpg = QuadrupedCpg(config, gait, method=method, init='paper')
        if feed is not None:
            self.cpg.set_feed(feed)
        self.reset()
        try:
            self.omega_base = 2.0 * math.pi / cycle_period(config, gait, method=method)
        except RuntimeError:
            self.omega_base = 2.0 * math.pi / self._period_guess()
        self.t = None
        self._last_h1 = None
        self._crossings: list = []
        self._init_crossings()

    # -- events for the host to log ------------------------------------------------------------
    def _event(self, level, text):
        self.events.append(Event(level, text))
        del self.events[:-50]

    def take_events(self):
        ev, self.events = self.events, []
        return ev

    # -- configuration ---------------------------------------------------------------------------
    def _period_guess(self) -> float:
        c = self.cpg.config
        p = theory.period(c.tr, c.ta, c.b, c.a)
        return p if p > 0 else 4.0 * (c.tr + c.ta)

    def set_config(self, config: CpgConfig) -> None:
        """New CPG parameters, applied live: the state is kept, the outputs stay continuous."""
        config.validate()
        old = self.base_config
        self.base_config = config
        self._apply_time_scale(self.time_scale)
        if old.tr + old.ta != config.tr + config.ta:
            # the period scales with Tr and Ta together; the crossing tracker refines the rest
            self.omega_base *= (old.tr + old.ta) / (config.tr + config.ta)
            self._crossings.clear()

    def set_foot(self, foot: FootPathParams) -> None:
        """New foot-path parameters, applied live (the current command is re-planned with them)."""
        foot.validate()
        self.foot = foot
        self.tracker.p = foot
        if self.last_cmd_time is not None:
            self.set_cmd_vel(*self.cmd, self.last_cmd_time)

    def set_gait(self, gait: str) -> None:
        self.cpg.set_gait(gait)

    def set_mapping(self, mapping: LegMappingParams) -> None:
        mapping.validate()
        if mapping.hip_gain != self.mapping.hip_gain and self.last_cmd_time is None:
            self.hip_target = np.full(4, mapping.hip_gain)
        self.mapping = mapping

    def _apply_time_scale(self, scale: float) -> None:
        c = self.base_config
        self.cpg.set_config(c.with_(tr=c.tr * scale, ta=c.ta * scale))
        self.time_scale = scale

    def reset(self) -> None:
        """Back to the gait's phase pattern (or the paper-like start if the pattern cannot exist)."""
        # the limit cycle's states do not depend on the time scale (Tr and Ta scaled together only
        # slow the same orbit down), so the pattern is computed once for the base parameters and
        # cached: a reset in a callback (resuming from standing) costs no integration
        try:
            self.cpg.net.set_state(*start_state(self.base_config, self.cpg.gait, method=self.cpg.method))
        except RuntimeError as exc:
            self._event('warn', f'{exc}: starting from the paper-like state instead')
            self.cpg.reset('paper')
        self._crossings = []
        self._last_h1 = None
        self._init_crossings()

    def _init_crossings(self):
        """Each leg's last upward H crossing in base time, as the gait's phase pattern places it."""
        omega = getattr(self, 'omega_base', None)
        period = 2.0 * math.pi / omega if omega else self._period_guess()
        lags = np.array(gait_phases(self.cpg.gait))
        self.sigma_up = getattr(self, 'sigma', 0.0) - lags * period
        self._h_prev = self.cpg.h.copy()

    # -- sensors (closed loop) ------------------------------------------------------------------
    def observe(self, t: float, positions, velocities, switches, efforts=None) -> None:
        """Joint sensor frame in CHANNELS order (potentiometer angles, speeds, end switches) and, when
        known, each motor's drive (the boards' PWM duty, ``joint_states`` effort): the load a leg feels."""
        pos = np.asarray(positions, float)
        vel = np.asarray(velocities, float)
        sw = np.asarray(switches, float)
        if pos.shape != (16,) or vel.shape != (16,) or sw.shape != (16,):
            raise ValueError('sensor frame must have 16 positions, velocities and switch states')
        if efforts is not None:
            eff = np.asarray(efforts, float)
            if eff.shape == (16,) and np.all(np.isfinite(eff)):
                self.efforts = eff
        self.sensors = (t, pos, vel, sw)
        self.claws.observe(t, pos[3::4], vel[3::4], sw[3::4])

    def observe_imu(self, t: float, accel) -> bool:
        """The body imu's specific force [m/s^2] in base_link (imu_link is fixed on it, unrotated; at rest
        gravity's reaction: +z when the body is level). Only the dismount uses it (how far the body is from
        level before the front claws let go); a reading that is not finite or not of the order of gravity
        (free fall, a broken sensor) is ignored. Returns whether it was taken."""
        a = np.asarray(accel, float)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or not 2.0 <= float(np.linalg.norm(a)) <= 40.0:
            return False
        self.accel = (float(t), a.copy())
        return True

    @property
    def wants_imu(self) -> bool:
        """Whether the imu is of use now (a dismount waiting or running): a host that reads it on
        demand (the offline loop) feeds it only then."""
        return self.dismount_pending is not None or (self.transition is not None
                                                     and self.transition.kind == 'dismount')

    # -- commands --------------------------------------------------------------------------------
    def set_cmd_vel(self, v: float, w: float, t: float | None = None) -> None:
        """Trajectory reference (m/s forward, rad/s yaw). ValueError for non-finite values."""
        gait = command_to_gait(v, w, self.mapping.hip_gain, self.loco)
        self.last_cmd_time = t if t is not None else self.t
        self.cmd = (v, w)
        self.cmd_timed_out = False
        if self.p.leg_mapping == 'foot':
            gait = self._foot_gait(v, w)
        if gait.standing:
            self.standing = True
            return
        if self.standing:
            self.standing = False
            if self.p.leg_mapping == 'paper':
                self.reset()  # hidden by the blend out of the standing posture
        if gait.time_scale != self.time_scale:
            self._apply_time_scale(gait.time_scale)
        self.hip_target = gait.hip_gain

    def _neutral_body(self) -> np.ndarray:
        return hip_to_body(np.array([self.tracker.neutral(k) for k in range(4)]), self.geometry)

    def _foot_gait(self, v: float, w: float) -> Gait:
        """Foot mapping: the body twist for (v, w) and the gait period for its stride.

        The fastest stance foot speed s sets the period ``T = stride / (s * duty)`` within
        [min_period, max_period] (Tr and Ta scaled at their ratio), so a normal command keeps the
        stride at ``stride``; slow commands shorten the stride at the longest period."""
        f = self.foot
        lin, ang = command_twist(v, w, f, self.geometry)
        s = foot_speed(lin, ang, self._neutral_body())
        if s < self.loco.stand_speed:
            return Gait(True, self.time_scale, np.zeros(4))
        # the period comes from the nominal stride; where the hips' range allows less (a thin trunk), the
        # stance speed is capped instead (_scaled_twist): the gait keeps its pace, the body goes slower
        period = float(np.clip(f.stride / (s * f.duty_factor), f.min_period, f.max_period))
        self.twist_target = np.concatenate([lin, ang])
        return Gait(False, period / self.base_period, np.full(4, self.mapping.hip_gain))

    # -- the loop --------------------------------------------------------------------------------
    def update(self, t: float) -> Output | None:
        """Advance to time t; the references for it, or None while the foot mapping still waits
        for its first joint sensor frame (it starts from the measured posture)."""
        p = self.p
        if (p.cmd_vel_timeout > 0.0 and self.last_cmd_time is not None and not self.standing
                and t - self.last_cmd_time > p.cmd_vel_timeout):
            self._event('warn', f'no cmd_vel for {p.cmd_vel_timeout:g} s: standing still')
            self.standing = True
            self.cmd_timed_out = True
        if self.t is not None:
            dt = t - self.t
            if dt < 0.0:
                self._event('warn', f'time jumped back by {-dt:.3f} s: resetting the CPG')
                self.reset()
            elif dt > p.max_catchup:
                self.skipped_gaps += 1
                self._event('warn', f'time jumped ahead by {dt:.3f} s: not integrated (gap skipped)')
            elif dt > 0.0:
                self._blend(dt)
                if self.running and not self._frozen():
                    self._apply_reflexes()
                    self._integrate(dt)
                elif self.held:
                    self.hold_time += dt
        self.t = t
        if self.dismount_pending is not None:
            self._start_pending_dismount(t)
        if self.transition is not None:
            return self._transition_references(t)
        out = self._references(t)
        self._watch_stall(t)
        return out

    # -- mount ------------------------------------------------------------------------------------
    def start_transition(self, kind: str, t: float | None = None) -> tuple:
        """'mount': from standing on the ground onto the bark surface in front (``mounting.Mounting``),
        then the climbing gait; 'dismount': from standing on the bark at its foot back onto the ground
        (``dismounting.Dismounting``). Returns (accepted, message)."""
        if kind not in ('mount', 'dismount'):
            return False, f'unknown transition {kind!r}: mount or dismount'
        if self.p.surface != 'bark' or self.sensors is None:
            return False, f'{kind} needs surface bark and a joint sensor frame'
        now = self.sensors[0] if t is None else t
        if kind == 'mount':
            if self.mode != 'ground':
                return False, f'mount needs the robot on the ground, it is {self.mode}'
            self.transition = Mounting(self.mount_params, self.geometry)
            self.transition.start(now, self.sensors[1])
            self.mode = 'mounting'
        else:
            if self.mode != 'climbing':
                return False, f'dismount needs the robot on the bark, it is {self.mode}'
            if self.dismount_pending is not None:
                return False, 'a dismount is already waiting to start'
            # the gait first comes to a stand: a step under way ends, its claw closes and grips
            self.dismount_pending = now
            self.standing = True
            self._event('info', 'dismount: waiting for the robot to stand with four claws gripping')
            return True, 'dismounting: waiting for the robot to stand with four claws gripping'
        self.standing = True
        self._event('info', self.transition.status())
        return True, self.transition.status()

    def _start_pending_dismount(self, t: float) -> None:
        """A requested dismount starts once the robot stands, no leg in swing, four claws gripping; after
        ``dismount_wait`` it is given up with the reason."""
        grips = int(sum(bool(x) for x in self.claws.gripping))
        swinging = [f'LEG{k + 1}' for k in np.flatnonzero(self.claws.swinging)]
        if self.standing and not swinging and grips == 4:
            self.dismount_pending = None
            self.transition = Dismounting(self.mount_params, self.geometry)
            self.transition.start(t, self.sensors[1], self.claws.gripping)
            self.mode = 'dismounting'
            self._event('info', self.transition.status())
        elif t - self.dismount_pending > self.dismount_wait:
            self.dismount_pending = None
            why = (f'dismount refused: after {self.dismount_wait:g} s {grips} claws grip'
                   + (f', {" ".join(swinging)} in swing' if swinging else '') + ' (it starts from four, standing)')
            self.transition_outcome = ('dismount', False, why)
            self.mount_report = why
            self._event('error', why)

    def stop_transition(self, t: float | None = None) -> str:
        """Stop a running mount or dismount where it is: the posture held, every claw closed."""
        tr = self.transition
        if tr is None and self.dismount_pending is not None:
            self.dismount_pending = None
            self.transition_outcome = ('dismount', False, 'dismount stopped by command before it started')
            return 'dismount stopped by command before it started'
        if tr is None or tr.state != 'running':
            return 'no mount or dismount running'
        tr.abort(self.t if t is None else t, 'stopped by command')
        self.claws.claw_cmd[:] = tr.claw_cmd
        self.transition_outcome = (tr.kind, False, tr.status())
        self.mount_report = tr.status()
        self._event('warn', tr.status())
        return tr.status()

    def take_transition_outcome(self):
        """(kind, ok, message) of a mount that has ended since the last call, or None."""
        out, self.transition_outcome = self.transition_outcome, None
        return out

    def _transition_references(self, t: float) -> Output:
        tr = self.transition
        self.standing = True                       # the gait waits (cmd_vel is ignored) until mounted
        before = (tr.state, tr.stage)
        if self.accel is not None and hasattr(tr, 'observe_imu'):
            tr.observe_imu(*self.accel)
        pos = tr.update(t, self.sensors[1], self.claws.gripping, self.sensors[3][3::4] < -0.5)
        self.claws.claw_cmd[:] = tr.claw_cmd       # the claw judgement (observe) knows what was commanded
        if (tr.state, tr.stage) != before:
            self._event('error' if tr.state == 'failed' else 'info', tr.status())
            if tr.state in ('done', 'failed'):
                self.transition_outcome = (tr.kind, tr.state == 'done', tr.status())
                self.mount_report = tr.status()
        if tr.state == 'done' and tr.kind == 'dismount':
            self.transition, self.mode = None, 'ground'
            self.tracker.feet, self._t_feet = None, None   # standing on the ground from the measured posture
            self.claws.state = [LegState.STANCE] * 4
            self.claws._lost = [False] * 4
            self.claws.due[:] = False
        elif tr.state == 'done':
            self.transition, self.mode = None, 'climbing'
            self.tracker.feet, self._t_feet = None, None   # the gait starts from the measured posture, now
            self.claws.state = [LegState.STANCE] * 4
            self.claws._lost = [False] * 4             # losses judged during the sequence were its own retries
            self.claws.due[:] = False
        self._last_pos = pos
        return Output(self._names, pos, self.cpg.h, self.rates(), np.zeros(4))

    def _watch_stall(self, t: float) -> None:
        """A hold longer than ``stall_time`` while commanded to move is a stall, reported once."""
        moving = self.running and not self.standing
        if not (self.held and moving):
            if self.stall:
                self._event('info', f'gait moving again after a stall ({self.stall})')
            self.hold_start, self.stall = None, ''
            return
        if self.hold_start is None:
            self.hold_start = t
        elif not self.stall and t - self.hold_start > self.claws.p.stall_time:
            self.stall = self.claws.hold_reason or 'held'
            self.stalls += 1
            self._event('warn', f'gait stalled for {t - self.hold_start:.1f} s: {self.stall}')

    def _frozen(self) -> bool:
        """The CPG does not advance: standing, or held by the claw coordination."""
        # standing holds the CPG: stance feet keep their place, a swing under way finishes on its own
        # clock and its claw closes, so the robot ends up standing with every claw closed
        return self.standing or self.held

    def _apply_reflexes(self) -> None:
        """Stretch reflex (closed loop): a hip lagging its reference slows its own oscillator."""
        feed = self.base_feed.copy()
        if self.p.feedback and self.sensors is not None and self.p.stretch_gain > 0.0:
            err = np.clip(self._last_hip_ref - self.sensors[1][0::4], -0.5, 0.5)
            sign = np.sign(self.hip_now) + (self.hip_now == 0)
            feed[0::2] -= self.p.stretch_gain * err * sign
            feed[1::2] += self.p.stretch_gain * err * sign
        self.cpg.set_feed(feed)

    def _integrate(self, dt: float) -> None:
        n = max(1, math.ceil(dt / self.p.integration_step - 1e-9))
        for _ in range(n):
            self.cpg.step(dt / n)
        self.tau += dt
        ds = dt / self.time_scale
        self.sigma += ds
        h = self.cpg.h
        up = (self._h_prev < 0.0) & (h >= 0.0)
        if np.any(up):
            frac = -self._h_prev[up] / (h[up] - self._h_prev[up])
            self.sigma_up[up] = self.sigma - ds * (1.0 - frac)
        self._track_period(self.sigma, float(h[0]))
        self._h_prev = h.copy()
        if not np.all(np.isfinite(self.cpg.u)):
            self._event('error', 'CPG state diverged: resetting to the phase pattern')
            self.reset()

    def _blend(self, dt: float) -> None:
        tau = self.p.stand_transition
        target = 1.0 if self.standing else 0.0
        step = 1.0 if tau <= 0.0 else dt / tau
        self.stand_level += float(np.clip(target - self.stand_level, -step, step))
        self.hip_now += (self.hip_target - self.hip_now) * min(1.0, dt / self.p.gain_filter)

    def rates(self) -> np.ndarray:
        """dH_k/dt at the current state."""
        du, _ = self.cpg.net.derivatives(self.cpg.u, self.cpg.v)
        dy = (self.cpg.u > 0.0) * du
        return dy[0::2] - dy[1::2]

    def _track_period(self, sigma: float, h1: float) -> None:
        """The base period from H1's upward crossings in base time (holds and stands excluded)."""
        if self._last_h1 is not None and self._last_h1[1] < 0.0 <= h1 and h1 != self._last_h1[1]:
            s0, x0 = self._last_h1
            self._crossings.append(s0 + (sigma - s0) * (-x0) / (h1 - x0))
            self._crossings = self._crossings[-4:]
            if len(self._crossings) >= 3:
                period = float(np.mean(np.diff(self._crossings)))
                if period > 0.0:
                    self.omega_base = 2.0 * math.pi / period
        self._last_h1 = (sigma, h1)

    def _references(self, t: float) -> Output:
        h = self.cpg.h
        hdot = self.rates()
        if self.p.leg_mapping == 'foot':
            return self._foot_references(t, h, hdot)
        names, pos, lift = joint_references(h, hdot, self.omega, self.mapping, self.hip_now)
        self._last_hip_ref = pos[0::4].copy()
        if self.stand_level > 0.0:
            _, stance = stance_references(self.mapping)
            pos = (1.0 - self.stand_level) * pos + self.stand_level * stance
            pos[3::4] = 0.0  # claws closed while standing or settling into it
        return Output(names, pos, h, hdot, lift)

    def _foot_references(self, t: float, h, hdot) -> Output:
        f = self.foot
        duty = f.duty_factor
        theta = leg_phases(self.sigma, self.sigma_up, self.base_period, duty)
        if self.tracker.feet is None:
            if self.sensors is None:
                return None  # the foot path starts from the measured posture: wait for the first frame
            q = self.sensors[1]
            self.tracker.capture(np.column_stack(forward(q[0::4], q[1::4], q[2::4], self.geometry)))
        gated = self.p.surface == 'bark' and self.p.feedback
        dt = 0.0 if self._t_feet is None else max(0.0, t - self._t_feet)
        self._t_feet = t
        sw = self.sensors[3][3::4] if self.sensors is not None else np.zeros(4)
        window = theta >= duty
        if self.standing:
            window = np.zeros(4, bool)  # no new lift-offs; swings under way finish
        period = self.period
        slips = self.claws.slips
        may_advance = self.claws.step(t, dt, window, (1.0 - duty) * period, sw, gated=gated,
                                      contact=self._blocked(), reach_rate=self._reach_rates())
        if self.claws.slips > slips:
            self._event('warn', self.claws.last_slip)
        p = self.p
        if gated and may_advance and p.upper_hold:
            off = [k for k in (0, 1) if self.claws.state[k] != LegState.STANCE]
            if off:
                # one upper claw alone carries the weight's moment: the body waits for the other
                may_advance = False
                self.claws.hold_reason = f'body waits while upper LEG{off[0] + 1} is off the bark'
        self.held = gated and not may_advance and self.running
        ds = self.tau - self._tau_feet
        self._tau_feet = self.tau
        if dt > 0.0 and not self.standing and self.running:
            # the fraction of time the gait advances (CPG time / controller time), over about a period
            k = min(1.0, dt / max(period, 1e-3))
            self.advance += (min(1.0, ds / dt) - self.advance) * k
        self.twist_now += (self._twist_goal() - self.twist_now) * min(1.0, dt / self.p.gain_filter)
        lin, ang = self._scaled_twist(period)
        swinging = self.claws.swinging
        retry = np.array([st == LegState.RETRY for st in self.claws.state])
        measured = self._measured_feet()
        p = self.p
        reaching = np.array([st == LegState.REACH for st in self.claws.state])
        landed = self._reaching & ~reaching & ~swinging
        # a foot that has reached the surface stops pushing: its reference goes back to where it is
        # (``touch_press`` into it), so the reach does not lever the body off the other claws; at the fitted
        # surface when that lies deeper, for a foot its own leg felt no deeper than ``felt_depth`` (a fit
        # deeper than a felt foot presses it into the bark: about 15 N per millimetre, on the other claws'
        # pull-off)
        with np.errstate(invalid='ignore'):
            deeper = np.where(self.tracker._planed, np.fmin(measured[:, 2], self.tracker.surface_z), measured[:, 2])
            felt_floor = np.fmax(deeper, measured[:, 2] - p.felt_depth)
            floor = np.where(self.claws.model_contact, deeper, felt_floor)
        self.tracker.feet[landed, 2] = floor[landed] - p.touch_press
        start = reaching & ~self._reaching
        self._reach_z[start] = self.tracker.feet[start, 2]
        self._reaching = reaching
        self.tracker.feet[reaching, 2] = self._reach_z[reaching] - self.claws.reached[reaching]
        support = [self.claws.gripping[j] and self.claws.state[j] == LegState.STANCE for j in range(4)]
        radius = self.foot.surface_radius + self.geometry.foot_radius if self.foot.surface_radius > 0.0 else 0.0
        if self.p.surface_from == 'filtered':
            # where a gripped foot really is relative to its reference changes slowly (it sinks in, the leg
            # lags under load); the potentiometers' noise on it does not: low-pass the offset
            off = measured - self.tracker.feet
            if self._fit_offset is None:
                self._fit_offset = off.copy()
            a = min(1.0, dt / self.p.fit_filter)
            sup = np.array(support)
            fresh = ~sup | ~self._fit_support
            self._fit_offset[fresh] = off[fresh]
            self._fit_offset[~fresh] += a * (off[~fresh] - self._fit_offset[~fresh])
            self._fit_support = sup
            feet = self.tracker.feet + self._fit_offset
        else:
            feet = self.tracker.feet if self.p.surface_from == 'references' else measured
        plane = fit_surface(hip_to_body(feet, self.geometry), support, radius) if gated else None
        self.tracker.update(self.claws.swing_u, swinging, lin, ang, ds, duty * period, self._search_offsets(lin, ang),
                            retry, self.claws.gripping, dt, measured, plane=plane)
        try:
            q1, q2, q3 = self.tracker.joint_angles()
        except ValueError as exc:
            self._event('error', f'foot path out of reach ({exc}): holding the last references')
            return Output(self._names, self._last_pos, h, hdot, swinging.astype(float))
        pos = np.empty(16)
        pos[0::4], pos[1::4], pos[2::4], pos[3::4] = q1, q2, q3, self._claw_output(dt)
        self._last_hip_ref = pos[0::4].copy()
        self._last_pos = pos
        return Output(self._names, pos, h, hdot, swinging.astype(float))

    def _claw_output(self, dt: float) -> np.ndarray:
        """Claw references: opening at once, closing at no more than ``claw_close_rate`` (bark, with
        sensors). A claw slammed shut strikes the bark with its motor's full torque before it has a hold,
        prying its own foot off and levering the body away from the other claws; closing at a bounded
        rate it meets the bark with the small torque of a small tracking error."""
        target = self.claws.claw_cmd
        rate = self.p.claw_close_rate
        if self._claw_out is None or rate <= 0.0 or self.p.surface != 'bark':
            self._claw_out = np.array(target, float)
        else:
            self._claw_out = np.where(target >= self._claw_out, target,
                                      np.maximum(target, self._claw_out - rate * max(dt, 0.0)))
        return self._claw_out.copy()

    def _near_surface(self) -> np.ndarray:
        """Reaching feet within ``probe_height`` of where the fitted surface lies under them."""
        if self.sensors is None or self.tracker.feet is None:
            return np.zeros(4, bool)
        above = self._measured_feet()[:, 2] - self.tracker.surface_z
        with np.errstate(invalid='ignore'):
            return self._reaching & self.tracker._planed & (above < self.p.probe_height)

    def _reach_rates(self) -> np.ndarray:
        """How fast each reaching foot goes on: ``reach_speed`` until it is within ``probe_height`` of the
        fitted surface, then ``probe_speed``: slowly enough that the legs' own tracking lag stays well
        below ``probe_depth``, so that a lag that large is the bark pushing back, felt early (the
        position-controlled leg presses the bark with some 15 N per millimetre of lag)."""
        return np.where(self._near_surface(), self.claws.p.probe_speed, self.claws.p.reach_speed)

    def _blocked(self) -> np.ndarray:
        """Feet the surface stops, from the joint sensors: a landed foot (its swing's own lag died out)
        that is more than ``contact_depth`` short of its reference into the surface is held back by it."""
        if self.sensors is None or self.tracker.feet is None:
            return np.zeros(4, bool)
        measured_z = self._measured_feet()[:, 2]
        lag = measured_z - self.tracker.feet[:, 2]
        blocked = self._reaching & (lag > np.where(self._near_surface(), self.p.probe_depth, self.p.contact_depth))
        # a foot that has come down to where the gripped feet show the surface is on it (the body may
        # give way to a pushing foot rather than stop it, so the lag alone can miss the contact)
        expected = self.tracker.surface_z
        with np.errstate(invalid='ignore'):
            arrived = self._reaching & self.tracker._planed & (measured_z <= expected + self.p.arrive_tolerance)
        if self.efforts is not None and self.p.contact_drive > 0.0:
            # the elevation motor's drive grows as the surface holds the foot back: a load cell's view
            # (its drive once the swing's own transient has died out is the reference)
            drive = self.efforts[1::4]
            t = self.sensors[0]
            settled = self._reaching & np.array([t - self.claws.since[k] >= self.claws.p.reach_settle
                                                 for k in range(4)])
            start = settled & ~self._reach_drive_set
            self._reach_drive[start] = drive[start]
            self._reach_drive_set = settled
            blocked |= settled & ~start & (np.abs(drive - self._reach_drive) > self.p.contact_drive)
        # a reaching foot that pushes the body off the surface strains the gripped feet: their legs'
        # lags change from what they were when the reach began to be judged; that too says the foot is
        # on the surface (and must push no further). Their standing lags are not evidence: on a trunk a
        # gripped leg commonly lags a few millimetres.
        t = self.sensors[0]
        judged = self._reaching & np.array([t - self.claws.since[k] >= self.claws.p.reach_settle for k in range(4)])
        for k in np.nonzero(judged & ~self._lag_set)[0]:
            self._lag0[k] = lag
        self._lag_set = judged.copy()
        strained = np.zeros(4, bool)
        for k in np.nonzero(judged)[0]:
            strained[k] = any(self.claws.gripping[j] and not self._reaching[j]
                              and abs(lag[j] - self._lag0[k][j]) > self.p.strain_limit for j in range(4))
        felt = blocked | strained
        self.claws.model_contact[self._reaching] = (arrived & ~felt)[self._reaching]
        return felt | arrived

    def _surface(self, measured) -> np.ndarray:
        """Where the surface lies off each leg's neutral depth, from the measured gripped feet."""
        return surface_offsets(hip_to_body(measured, self.geometry), self._neutral_body(), self.claws.gripping)

    def _measured_feet(self) -> np.ndarray:
        """Foot centres (hip frames) from the joint potentiometers."""
        q = self.sensors[1]
        return np.column_stack(forward(q[0::4], q[1::4], q[2::4], self.geometry))

    def _twist_goal(self) -> np.ndarray:
        return np.zeros(6) if self.standing else self.twist_target

    def _scaled_twist(self, period: float):
        """The twist stance feet follow while the gait advances: the command's, raised by the
        measured advance fraction so that holds do not slow the robot down (``speed_compensation``),
        and capped so that no stance foot travels more than ``max_stride`` in a stance."""
        lin, ang = self.twist_now[:3], self.twist_now[3:]
        s = foot_speed(lin, ang, self._neutral_body())
        if s <= 0.0:
            return lin, ang
        gain = 1.0 / max(self.advance, 0.5) if self.p.speed_compensation else 1.0
        cap = min(self.foot.max_stride, self.tracker.stride_limit()) / (s * self.foot.duty_factor * period)
        g = min(gain, cap)
        return lin * g, ang * g

    def _search_offsets(self, lin, ang) -> np.ndarray:
        """Hip-frame touchdown offsets from the support search (along the motion, outward, deeper)."""
        off = np.zeros((4, 3))
        srch = self.claws.search
        if not np.any(srch):
            return off
        body = self._neutral_body()
        for k in range(4):
            if not np.any(srch[k]):
                continue
            u = lin + np.cross(ang, body[k])
            n = float(np.linalg.norm(u[:2]))
            along = (u[:2] / n) if n > 1e-9 else np.array([1.0, 0.0])
            side = 1.0 if k in (0, 2) else -1.0
            off[k] = [srch[k, 0] * along[0], srch[k, 0] * along[1] * side + srch[k, 1], -srch[k, 2]]
        return off

    def _search_reachable(self, k: int, search) -> bool:
        lin, ang = self._scaled_twist(self.period)
        self.claws.search[k], keep = search, self.claws.search[k].copy()
        try:
            point = self.tracker.feet[k] + self._search_offsets(lin, ang)[k]
        finally:
            self.claws.search[k] = keep
        return self.tracker.reachable(k, point)

    @property
    def base_period(self) -> float:
        """The gait period in base time (at time scale 1)."""
        return 2.0 * math.pi / self.omega_base

    @property
    def omega(self) -> float:
        """The gait's angular frequency in CPG (controller) time [rad/s]."""
        return self.omega_base / self.time_scale

    @property
    def period(self) -> float:
        """The gait period in CPG time [s] (holds excluded)."""
        return self.base_period * self.time_scale

    def status(self) -> dict:
        c = self.cpg.config
        return {'gait': self.cpg.gait, 'running': str(self.running), 'standing': str(self.standing),
                'period_s': f'{self.period:.4f}', 'tr': f'{c.tr:g}', 'ta': f'{c.ta:g}', 'b': f'{c.b:g}',
                'u0': f'{c.u0:g}', 'a': f'{c.a:g}', 'c': f'{c.c:g}',
                'H': ' '.join(f'{x:+.4f}' for x in self.cpg.h),
                'cmd_vel': f'{self.cmd[0]:+.3f} m/s {self.cmd[1]:+.3f} rad/s',
                'time_scale': f'{self.time_scale:.3f}', 'hip_gains': ' '.join(f'{g:+.3f}' for g in self.hip_now),
                'skipped_time_gaps': str(self.skipped_gaps), 'resets': str(self.resets),
                'leg_mapping': self.p.leg_mapping, 'surface': self.p.surface, 'feedback': str(self.p.feedback),
                'cpg_held': str(self.held), 'held_time_s': f'{self.hold_time:.2f}',
                'claw_states': ' '.join(s.name for s in self.claws.state),
                'gripping': ' '.join(str(int(g)) for g in self.claws.gripping),
                'no_support_events': str(self.claws.no_support_events), 'support_report': self.claws.report,
                'slips': str(self.claws.slips), 'last_slip': self.claws.last_slip,
                'hold_reason': self.claws.hold_reason, 'stall': self.stall, 'stalls': str(self.stalls),
                'min_gripping': str(self.claws.min_gripping_seen), 'advance_fraction': f'{self.advance:.3f}',
                'mode': self.mode, 'transition': self.transition.status() if self.transition else ''}


