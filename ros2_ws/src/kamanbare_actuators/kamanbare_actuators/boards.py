"""The four per-leg motor boards (MSP430 + L298 on the real robot), ROS-free.

Each of the 16 channels (``kamanbare_description.names.CHANNELS``: j11, j12, j13, claw1, j21, ...) runs a position
loop from its joint reference and its potentiometer reading to a PWM duty in [-1, 1]:

    e = ref - pos
    duty = kp * e + ki * integral(e) - kd * vel        (derivative on the measurement, no kick)

* velocity ``vel`` is estimated from the potentiometer: the finite difference over the control
  period, low-pass filtered with time constant ``vel_filter`` (the readings are noisy and quantised);
* anti-windup: the integral only grows while the output is not saturated in the same direction,
  and is clamped to ``|ki * integral| <= i_limit``;
* micro switches: a channel whose switch at one end is closed is never driven further that way
  (duty forced to 0 and the integral reset), and references are limited to the joint's course;
* references: a reference outside the joint limits is clamped (reported); NaN/inf or an unknown
  channel name is rejected (reported) and the channel keeps its previous reference; a frame of more
  than ``MAX_REFERENCE_NAMES`` entries is rejected whole. Before the first reference a joint holds
  the posture first measured, and a closed claw keeps closing.
* potentiometer readings: one that is not finite or lies more than ``PLAUSIBLE_MARGIN`` (0.5 rad)
  beyond its joint's limits (the mechanical end stops: no sensor of this joint can read it) is
  rejected and the channel's last accepted reading stands in for it (counted in
  ``rejected_readings``); a first frame with such a reading is refused (ValueError).

Safety: ``enabled = False`` gives zero PWM on every joint, while claws keep being driven to their
state (a climbing robot must not let go). The watchdog: when references stop arriving for longer
than ``watchdog_timeout`` (once they have started), every joint holds the posture it had when they
stopped (its measured position at that moment) and claws that were closed stay closed; it clears
when references return.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from kamanbare_description.names import CHANNELS, LEGS

N = len(CHANNELS)
IS_CLAW = np.array([c.startswith('claw') for c in CHANNELS])
KIND = tuple('claw' if c.startswith('claw') else ('hip', 'elevation', 'knee')[int(c[2]) - 1] for c in CHANNELS)
KINDS = ('hip', 'elevation', 'knee', 'claw')
INDEX = {c: i for i, c in enumerate(CHANNELS)}
CLAW_CLOSED_BELOW = 0.1  # rad: a claw reference below this counts as "closed"
CLAW_HOLD_BELOW = 0.5    # rad: a measured claw angle below this is a closed (or gripping) claw
PLAUSIBLE_MARGIN = 0.5   # rad: a potentiometer reading further than this beyond the joint limits is not real
MAX_REFERENCE_NAMES = 4 * N


@dataclass
class Gains:
    kp: float
    ki: float
    kd: float
    i_limit: float = 0.3  # largest integral contribution to the duty

    def validate(self, kind: str):
        for k, v in self.__dict__.items():
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f'{kind}.{k} must be a finite number >= 0, got {v}')


def default_gains():
    return {'hip': Gains(15.0, 8.0, 0.3), 'elevation': Gains(15.0, 8.0, 0.3), 'knee': Gains(15.0, 8.0, 0.3),
            'claw': Gains(4.0, 0.0, 0.02, 0.0)}


@dataclass
class BoardParams:
    gains: dict = field(default_factory=default_gains)
    vel_filter: float = 0.01        # s, velocity low-pass time constant
    watchdog_timeout: float = 0.25  # s of controller time without references
    tracking_warn: float = 0.15     # rad, |error| above which a channel counts as not tracking
    saturation_warn: float = 0.5    # fraction of recent ticks saturated above which a board warns


class MotorBoards:
    def __init__(self, lower, upper, params: BoardParams | None = None):
        self.p = params or BoardParams()
        for kind in KINDS:
            self.p.gains[kind].validate(kind)
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        if self.lower.shape != (N,) or self.upper.shape != (N,) or np.any(self.lower >= self.upper):
            raise ValueError('joint limits must be 16 pairs with lower < upper')
        self._set_gain_arrays()
        self.enabled = True
        self.ref = np.full(N, np.nan)  # no reference yet: hold the first measured posture
        self.integral = np.zeros(N)
        self.vel = np.zeros(N)
        self.pos = None
        self.duty = np.zeros(N)
        self.t = None
        self.last_ref_time = None
        self.watchdog = False
        self.watchdog_trips = 0
        self.hold = None
        self.switch_hits = np.zeros(N, dtype=int)
        self.rejected = 0
        self.rejected_readings = 0
        self.clamped = 0
        self.last_problem = ''
        self._sat = np.zeros(N)

    def _set_gain_arrays(self):
        g = self.p.gains
        self.kp = np.array([g[k].kp for k in KIND])
        self.ki = np.array([g[k].ki for k in KIND])
        self.kd = np.array([g[k].kd for k in KIND])
        self.i_limit = np.array([g[k].i_limit for k in KIND])

    def set_gains(self, kind: str, gains: Gains):
        if kind not in KINDS:
            raise ValueError(f'unknown channel kind {kind!r}; one of {KINDS}')
        gains.validate(kind)
        self.p.gains[kind] = gains
        self._set_gain_arrays()

    # -- references -----------------------------------------------------------------------------
    def set_references(self, names, positions, t: float):
        """Take a reference frame (any subset of the channels). Returns a list of problems found."""
        problems = []
        if len(names) > MAX_REFERENCE_NAMES or len(positions) > MAX_REFERENCE_NAMES:
            self.rejected += 1
            self.last_problem = f'reference of {max(len(names), len(positions))} entries: oversized, ignored'
            return [self.last_problem]
        names, positions = list(names), list(positions)
        if len(names) != len(positions):
            self.rejected += 1
            self.last_problem = f'reference has {len(names)} names but {len(positions)} positions: ignored'
            return [self.last_problem]
        for name, value in zip(names, positions):
            i = INDEX.get(name)
            if i is None:
                problems.append(f'unknown channel {name!r} rejected')
                self.rejected += 1
                continue
            try:
                value = float(value)
            except (TypeError, ValueError, OverflowError):
                value = math.nan
            if not math.isfinite(value):
                problems.append(f'{name}: reference {value} rejected')
                self.rejected += 1
                continue
            lo, hi = self.lower[i], self.upper[i]
            if value < lo or value > hi:
                problems.append(f'{name}: reference {value:.3f} outside [{lo:.3f}, {hi:.3f}] clamped')
                self.clamped += 1
                value = min(max(value, lo), hi)
            self.ref[i] = value
        if len(problems) < len(names):  # at least one channel accepted: the stream is alive
            self.last_ref_time = t
            if self.watchdog:
                self.watchdog = False
                self.hold = None
        if problems:
            self.last_problem = '; '.join(problems[:3])
        return problems

    # -- control --------------------------------------------------------------------------------
    def update(self, t: float, pos, switches=None) -> np.ndarray:
        """One control tick at controller time t [s] with potentiometer angles and switch states
        (-1 lower end closed, +1 upper end closed, 0 open). Returns the 16 duties."""
        pos = np.array(pos, float)
        if pos.shape != (N,):
            raise ValueError('potentiometer frame must be 16 angles')
        with np.errstate(invalid='ignore'):
            bad = ~np.isfinite(pos) | (pos < self.lower - PLAUSIBLE_MARGIN) | (pos > self.upper + PLAUSIBLE_MARGIN)
        if np.any(bad):
            names = ', '.join(CHANNELS[i] for i in np.flatnonzero(bad)[:3])
            if self.pos is None:
                raise ValueError(f'potentiometer frame: {names} not finite or beyond the joint limits')
            self.rejected_readings += int(bad.sum())
            self.last_problem = f'potentiometer reading of {names} not plausible: last reading kept'
            pos[bad] = self.pos[bad]
        sw = np.zeros(N) if switches is None else np.asarray(switches, float)
        dt = 0.0 if self.t is None else t - self.t
        if self.pos is not None and dt > 0.0:
            raw = (pos - self.pos) / dt
            alpha = dt / (self.p.vel_filter + dt)
            self.vel += alpha * (raw - self.vel)
        self.pos = pos.copy()
        self.t = t

        missing = np.isnan(self.ref)
        if np.any(missing):
            # until a reference arrives: joints hold the first measured posture; claws that are shut or
            # closed on bark (below CLAW_HOLD_BELOW) keep closing, so a gripping claw never lets go
            hold = pos.copy()
            shut = IS_CLAW & (pos < CLAW_HOLD_BELOW)
            hold[shut] = self.lower[shut]
            self.ref[missing] = hold[missing]
        ref = self.ref.copy()
        # the watchdog arms with the first reference: before it the boards hold the first posture
        if self.last_ref_time is not None and t - self.last_ref_time > self.p.watchdog_timeout:
            if not self.watchdog:
                self.watchdog = True
                self.watchdog_trips += 1
                hold = pos.copy()
                closed = IS_CLAW & (self.ref < CLAW_CLOSED_BELOW)
                hold[closed] = self.lower[closed]
                self.hold = hold
            ref = self.hold.copy()

        err = ref - pos
        if dt > 0.0:
            out_unsat = self.kp * err + self.ki * self.integral - self.kd * self.vel
            saturating = (np.abs(out_unsat) >= 1.0) & (np.sign(out_unsat) == np.sign(err))
            self.integral += np.where(saturating, 0.0, err * dt)
            with np.errstate(divide='ignore', invalid='ignore'):
                lim = np.where(self.ki > 0, self.i_limit / self.ki, 0.0)
            self.integral = np.clip(self.integral, -lim, lim)
        duty = self.kp * err + self.ki * self.integral - self.kd * self.vel
        duty = np.clip(duty, -1.0, 1.0)

        # never drive further into a closed end switch
        into = ((sw > 0.5) & (duty > 0.0)) | ((sw < -0.5) & (duty < 0.0))
        if np.any(into):
            self.switch_hits += into & (self.duty != 0.0)
            duty[into] = 0.0
            self.integral[into] = 0.0
        if not self.enabled:
            duty[~IS_CLAW] = 0.0
            self.integral[~IS_CLAW] = 0.0
        self._sat = 0.98 * self._sat + 0.02 * (np.abs(duty) >= 0.999)
        self.duty = duty
        self.err = err
        return duty

    # -- status ---------------------------------------------------------------------------------
    def board_status(self):
        """Per board (leg): (level 0 OK / 1 WARN / 2 ERROR, message, values dict)."""
        out = []
        err = getattr(self, 'err', np.zeros(N))
        for b in range(len(LEGS)):
            sl = slice(4 * b, 4 * b + 4)
            names = CHANNELS[sl]
            e = np.abs(err[sl])
            level, msgs = 0, []
            if not self.enabled:
                level, msgs = 1, ['disabled: zero PWM on the joints, claws hold']
            if self.watchdog:
                level = 2
                msgs.append('watchdog: no joint references, holding posture')
            # a claw commanded closed that stops on bark holds its error and its full closing duty by
            # design (that is the grip), so claws count only while they are commanded open
            closing = IS_CLAW[sl] & (self.ref[sl] < CLAW_CLOSED_BELOW)
            bad = [n for n, x, c in zip(names, e, closing) if x > self.p.tracking_warn and not c]
            if bad:
                level = max(level, 1)
                msgs.append('tracking error on ' + ', '.join(bad))
            sat = [n for n, s, c in zip(names, self._sat[sl], closing) if s > self.p.saturation_warn and not c]
            if sat:
                level = max(level, 1)
                msgs.append('saturated: ' + ', '.join(sat))
            values = {'enabled': str(self.enabled), 'watchdog': str(self.watchdog),
                      'watchdog_trips': str(self.watchdog_trips),
                      'rejected_references': str(self.rejected), 'clamped_references': str(self.clamped),
                      'rejected_readings': str(self.rejected_readings)}
            for n, x, d, h, s in zip(names, err[sl], self.duty[sl], self.switch_hits[sl], self._sat[sl]):
                values[f'{n}.tracking_error_rad'] = f'{x:+.4f}'
                values[f'{n}.duty'] = f'{d:+.3f}'
                values[f'{n}.switch_hits'] = str(int(h))
                values[f'{n}.saturation'] = f'{s:.2f}'
            if self.last_problem:
                values['last_reference_problem'] = self.last_problem
            out.append((level, '; '.join(msgs) or 'OK', values))
        return out
