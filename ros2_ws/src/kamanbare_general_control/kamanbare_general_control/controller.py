"""General Control's logic without ROS: CPG on a clock, cmd_vel, standing, joint references.

``GeneralController.update(t)`` advances to time t [s] (ROS time in the node, sim time in offline
runs) and returns the joint references for that instant. The node (``general_control_node``) is
glue: parameters in, ``update`` on its timer, messages out. Offline runs (``kamanbare_bringup``'s
in-process loop) call the same object, so both behave alike.

Time: each update integrates the CPG over the elapsed time in steps no longer than
``integration_step``. Time going backwards resets the CPG to the gait's phase pattern; a gap longer
than ``max_catchup`` is skipped (not integrated) and counted.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from . import theory
from .legs import LegMappingParams, joint_references, stance_references
from .locomotion import LocomotionParams, command_to_gait
from .network import CpgConfig, QuadrupedCpg, cycle_period


@dataclass
class ControllerParams:
    integration_step: float = 0.001
    max_catchup: float = 0.1
    cmd_vel_timeout: float = 0.0      # 0: the last command holds
    stand_transition: float = 0.5     # s to blend into / out of the standing posture
    gain_filter: float = 0.3          # s, time constant of hip-gain changes (steering, speed)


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
                 method: str = 'rk4', stand: bool = False, running: bool = True, feed=None):
        self.mapping = mapping or LegMappingParams()
        self.mapping.validate()
        self.loco = loco or LocomotionParams()
        self.p = params or ControllerParams()
        self.base_config = config
        self.time_scale = 1.0
        self.hip_target = np.full(4, self.mapping.hip_gain)
        self.hip_now = self.hip_target.copy()
        self.standing = stand
        self.stand_level = 1.0 if stand else 0.0
        self.running = running
        self.cmd = (0.0, 0.0)
        self.last_cmd_time = None
        self.cmd_timed_out = False
        self.skipped_gaps = 0
        self.resets = 0
        self.events: list[Event] = []
        self.cpg = QuadrupedCpg(config, gait, method=method, init='paper')
        if feed is not None:
            self.cpg.set_feed(feed)
        self.reset()
        try:
            self.omega = 2.0 * math.pi / cycle_period(config, gait, method=method)
        except RuntimeError:
            self.omega = 2.0 * math.pi / self._period_guess()
        self.t = None
        self._last_h1 = None
        self._crossings: list = []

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
            self.omega *= (old.tr + old.ta) / (config.tr + config.ta)
            self._crossings.clear()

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
        self.omega *= self.time_scale / scale
        self.time_scale = scale

    def reset(self) -> None:
        """Back to the gait's phase pattern (or the paper-like start if the pattern cannot exist)."""
        try:
            self.cpg.reset('phase')
        except RuntimeError as exc:
            self._event('warn', f'{exc}: starting from the paper-like state instead')
            self.cpg.reset('paper')
        self._crossings = []
        self._last_h1 = None

    # -- commands --------------------------------------------------------------------------------
    def set_cmd_vel(self, v: float, w: float, t: float | None = None) -> None:
        """Trajectory reference (m/s forward, rad/s yaw). ValueError for non-finite values."""
        gait = command_to_gait(v, w, self.mapping.hip_gain, self.loco)
        self.last_cmd_time = t if t is not None else self.t
        self.cmd = (v, w)
        self.cmd_timed_out = False
        if gait.standing:
            self.standing = True
            return
        if self.standing:
            self.standing = False
            self.reset()  # hidden by the blend out of the standing posture
        if gait.time_scale != self.time_scale:
            self._apply_time_scale(gait.time_scale)
        self.hip_target = gait.hip_gain

    # -- the loop --------------------------------------------------------------------------------
    def update(self, t: float) -> Output:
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
                if self.running and not self.standing:
                    self._integrate(dt)
        self.t = t
        return self._references(t)

    def _integrate(self, dt: float) -> None:
        n = max(1, math.ceil(dt / self.p.integration_step - 1e-9))
        for _ in range(n):
            self.cpg.step(dt / n)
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

    def _track_period(self, t: float, h1: float) -> None:
        if self._last_h1 is not None and self._last_h1[1] < 0.0 <= h1 and h1 != self._last_h1[1]:
            t0, x0 = self._last_h1
            self._crossings.append(t0 + (t - t0) * (-x0) / (h1 - x0))
            self._crossings = self._crossings[-4:]
            if len(self._crossings) >= 3:
                period = float(np.mean(np.diff(self._crossings)))
                if period > 0.0:
                    self.omega = 2.0 * math.pi / period
        self._last_h1 = (t, h1)

    def _references(self, t: float) -> Output:
        h = self.cpg.h
        hdot = self.rates()
        self._track_period(t, float(h[0]))
        names, pos, lift = joint_references(h, hdot, self.omega, self.mapping, self.hip_now)
        if self.stand_level > 0.0:
            _, stance = stance_references(self.mapping)
            pos = (1.0 - self.stand_level) * pos + self.stand_level * stance
            pos[3::4] = 0.0  # claws closed while standing or settling into it
        return Output(names, pos, h, hdot, lift)

    @property
    def period(self) -> float:
        return 2.0 * math.pi / self.omega

    def status(self) -> dict:
        c = self.cpg.config
        return {'gait': self.cpg.gait, 'running': str(self.running), 'standing': str(self.standing),
                'period_s': f'{self.period:.4f}', 'tr': f'{c.tr:g}', 'ta': f'{c.ta:g}', 'b': f'{c.b:g}',
                'u0': f'{c.u0:g}', 'a': f'{c.a:g}', 'c': f'{c.c:g}',
                'H': ' '.join(f'{x:+.4f}' for x in self.cpg.h),
                'cmd_vel': f'{self.cmd[0]:+.3f} m/s {self.cmd[1]:+.3f} rad/s',
                'time_scale': f'{self.time_scale:.3f}', 'hip_gains': ' '.join(f'{g:+.3f}' for g in self.hip_now),
                'skipped_time_gaps': str(self.skipped_gaps), 'resets': str(self.resets)}


