"""Measurements on CPG output traces H_k(t), with precise definitions.

All functions take ``t`` (shape (K,), seconds, increasing) and ``h`` (shape (K, L), one column per
oscillator, column 0 the reference leg LEG1).

Definitions
-----------
cycle
    The interval between two successive upward zero crossings of H_1 (found by linear
    interpolation between samples).
period
    The mean cycle length over the steady segment: the last ``steady_cycles`` cycles (default 5).
amplitude
    Per oscillator, half the peak-to-peak excursion (max - min) / 2 over the steady segment; the
    peaks themselves are reported as ``peak_max`` and ``peak_min``.
phase lag of leg k
    (t_k - t_1) / period, modulo 1, where t_1 is an upward crossing of H_1 and t_k the first upward
    crossing of H_k at or after it; the steady value is the circular mean over the steady segment.
    A lag of 0.25 means leg k reaches the same point of its cycle a quarter period after LEG1.
transient time
    Let every complete cycle be judged *settled* when, for every oscillator, its maximum within the
    cycle is within ``peak_tol`` (5%) of the steady ``peak_max`` and its phase lag is within
    ``lag_tol`` (0.02 cycle) of the steady lag. The transient time is the start time of the first
    cycle from which every later cycle is settled, and 0 when every cycle is settled from the first
    one on (the output was on its limit cycle from the start).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class CpgAnalysis:
    period: float
    amplitude: list
    peak_max: list
    peak_min: list
    phase_lags: list
    transient_time: float
    cycles: int
    oscillating: bool
    notes: list = field(default_factory=list)

    def summary(self, legs=('LEG1', 'LEG2', 'LEG3', 'LEG4')) -> str:
        if not self.oscillating:
            return 'no sustained oscillation: ' + '; '.join(self.notes)
        lines = [f'period          {self.period:.4f} s ({1.0 / self.period:.4f} Hz) over '
                 f'{self.cycles} steady cycles']
        lines.append('amplitude       ' + '  '.join(
            f'{n} {a:.4f} [{lo:+.4f}, {hi:+.4f}]'
            for n, a, lo, hi in zip(legs, self.amplitude, self.peak_min, self.peak_max)))
        lines.append('phase lag       ' + '  '.join(
            f'{n} {p:.4f}' for n, p in zip(legs, self.phase_lags)) + '  (cycles behind LEG1)')
        lines.append(f'transient time  {self.transient_time:.3f} s (peaks within 5%, lags within '
                     '0.02 cycle of steady state)')
        lines.extend('note: ' + n for n in self.notes)
        return '\n'.join(lines)


def upward_crossings(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Times of upward zero crossings of x (linear interpolation between samples)."""
    i = np.nonzero((x[:-1] < 0.0) & (x[1:] >= 0.0))[0]
    frac = -x[i] / (x[i + 1] - x[i])
    return t[i] + frac * (t[i + 1] - t[i])


def _circ_dist(a, b):
    d = (np.asarray(a) - np.asarray(b)) % 1.0
    return np.minimum(d, 1.0 - d)


def _circ_mean(x):
    ang = 2.0 * np.pi * np.asarray(x)
    return float((np.arctan2(np.sin(ang).mean(), np.cos(ang).mean()) / (2.0 * np.pi)) % 1.0)


def analyse(t, h, steady_cycles: int = 5, peak_tol: float = 0.05, lag_tol: float = 0.02,
            min_amplitude: float = 1e-3) -> CpgAnalysis:
    t = np.asarray(t, dtype=float)
    h = np.asarray(h, dtype=float)
    if h.ndim == 1:
        h = h[:, None]
    n_osc = h.shape[1]
    ref = upward_crossings(t, h[:, 0])
    tail = h[len(h) // 2:]
    nan = [float('nan')] * n_osc
    if len(ref) < 3 or np.ptp(tail[:, 0]) < 2 * min_amplitude:
        return CpgAnalysis(float('nan'), nan, nan, nan, nan, float('nan'), 0, False,
                           [f'fewer than 3 cycles of H_1 in {t[-1] - t[0]:.2f} s, or amplitude '
                            f'below {min_amplitude}'])
    crossings = [upward_crossings(t, h[:, k]) for k in range(n_osc)]
    n_cycles = len(ref) - 1
    steady = min(steady_cycles, n_cycles)
    starts, ends = ref[:-1], ref[1:]
    period = float(np.mean(ends[-steady:] - starts[-steady:]))

    cyc_peak = np.full((n_cycles, n_osc), np.nan)
    cyc_lag = np.full((n_cycles, n_osc), np.nan)
    for c in range(n_cycles):
        m = (t >= starts[c]) & (t < ends[c])
        cyc_peak[c] = h[m].max(axis=0)
        for k in range(n_osc):
            after = crossings[k][crossings[k] >= starts[c] - 1e-12]
            if len(after):
                cyc_lag[c, k] = ((after[0] - starts[c]) / (ends[c] - starts[c])) % 1.0
    seg = (t >= starts[-steady]) & (t < ends[-1])
    peak_max = h[seg].max(axis=0)
    peak_min = h[seg].min(axis=0)
    lags = [_circ_mean(cyc_lag[-steady:, k][np.isfinite(cyc_lag[-steady:, k])]) for k in range(n_osc)]
    lags[0] = 0.0
    notes = []
    settled = np.ones(n_cycles, dtype=bool)
    for c in range(n_cycles):
        peak_ok = np.all(np.abs(cyc_peak[c] - peak_max) <= peak_tol * np.abs(peak_max))
        lag_ok = np.all(np.isfinite(cyc_lag[c])) and np.all(_circ_dist(cyc_lag[c], lags) <= lag_tol)
        settled[c] = peak_ok and lag_ok
    if not settled[-1]:
        notes.append('the last cycle is not settled: run longer for a reliable steady state')
    unsettled = np.nonzero(~settled)[0]
    if len(unsettled) == 0:
        transient = 0.0
    elif unsettled[-1] + 1 < n_cycles:
        transient = float(starts[unsettled[-1] + 1] - t[0])
    else:
        transient = float('nan')
    amp = (peak_max - peak_min) / 2.0
    if np.any(amp < min_amplitude):
        notes.append('some oscillators are (nearly) silent')
    return CpgAnalysis(period, amp.tolist(), peak_max.tolist(), peak_min.tolist(), lags,
                       transient, steady, True, notes)
