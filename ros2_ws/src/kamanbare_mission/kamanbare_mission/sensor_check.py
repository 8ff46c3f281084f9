"""Plausibility checks of the environmental sensors and the sampling schedule, without ROS.

A reading is *bad* — never forwarded as a good sample — when it is not a finite number or lies
outside the sensor's physical range (ERROR), or when the sensor is *stuck*: its value has not
changed by more than ``stuck_tolerance`` for ``stuck_timeout_s`` seconds over at least
``stuck_min_readings`` readings (WARN: a live sensor always shows some noise). A sensor with no
reading for ``silence_timeout_s`` is *silent* (ERROR). Levels follow REP 107: 0 OK, 1 WARN, 2 ERROR.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

OK, WARN, ERROR = 0, 1, 2


@dataclass
class Verdict:
    level: int
    reason: str

    @property
    def ok(self) -> bool:
        return self.level == OK


@dataclass
class SensorChecker:
    name: str
    unit: str
    min_valid: float
    max_valid: float
    silence_timeout_s: float = 5.0
    stuck_timeout_s: float = 30.0
    stuck_min_readings: int = 5
    stuck_tolerance: float = 0.0
    value: float | None = None          # last reading that passed every check
    last_time: float | None = None      # time of the last reading, good or bad
    readings: int = 0
    rejected: int = 0
    _verdict: Verdict | None = None
    _run_value: float | None = None
    _run_start: float = 0.0
    _run_count: int = 0
    _started: float | None = None

    def start(self, now: float):
        if self._started is None:
            self._started = now

    def feed(self, raw, now: float) -> Verdict:
        self.start(now)
        self.readings += 1
        self.last_time = now
        try:
            v = float(raw)
        except (TypeError, ValueError):
            v = math.nan
        if not math.isfinite(v):
            verdict = Verdict(ERROR, f'{self.name}: reading is not a finite number ({raw!r})')
        elif not (self.min_valid <= v <= self.max_valid):
            verdict = Verdict(ERROR, f'{self.name}: {v:g} {self.unit} out of range '
                              f'[{self.min_valid:g}, {self.max_valid:g}]')
        else:
            if self._run_value is not None and abs(v - self._run_value) <= self.stuck_tolerance:
                self._run_count += 1
            else:
                self._run_value, self._run_start, self._run_count = v, now, 1
            stuck_for = now - self._run_start
            if self._run_count >= self.stuck_min_readings and stuck_for >= self.stuck_timeout_s:
                verdict = Verdict(WARN, f'{self.name}: stuck at {v:g} {self.unit} for {stuck_for:.1f} s '
                                  f'({self._run_count} readings)')
            else:
                verdict = Verdict(OK, f'{self.name}: {v:g} {self.unit}')
        if verdict.ok:
            self.value = v
        else:
            self.value = None
            self.rejected += 1
        if not math.isfinite(v) or not (self.min_valid <= v <= self.max_valid):
            self._run_value, self._run_count = None, 0
        self._verdict = verdict
        return verdict

    def check(self, now: float) -> Verdict:
        """The sensor's status now (silence included)."""
        self.start(now)
        since = self.last_time if self.last_time is not None else self._started
        silent = now - since
        if silent > self.silence_timeout_s:
            self.value = None
            what = 'no reading yet' if self.last_time is None else 'no reading'
            return Verdict(ERROR, f'{self.name}: {what} for {silent:.1f} s (timeout {self.silence_timeout_s:g} s)')
        if self._verdict is None:
            return Verdict(OK, f'{self.name}: waiting for the first reading')
        return self._verdict

    def good_value(self, now: float) -> float | None:
        """The last reading if the sensor is healthy now, else None."""
        return self.value if self.check(now).ok else None


@dataclass
class SamplingSchedule:
    """Periodic sampling: every ``every_m`` of height change and/or every ``every_s`` seconds (0 = off)."""
    every_m: float = 0.1
    every_s: float = 10.0
    _last_t: float | None = None
    _last_h: float | None = None

    def due(self, now: float, height: float | None) -> str | None:
        """Why a sample is due now ('height', 'period') or None; height None: no valid estimate
        (only the period counts)."""
        if self._last_t is None:
            self._last_t, self._last_h = now, height
            return None
        if self._last_h is None:
            self._last_h = height
        if (self.every_m > 0 and height is not None and self._last_h is not None
                and abs(height - self._last_h) >= self.every_m):
            return 'height'
        if self.every_s > 0 and now - self._last_t >= self.every_s:
            return 'period'
        return None

    def taken(self, now: float, height: float | None):
        self._last_t = now
        if height is not None:
            self._last_h = height
