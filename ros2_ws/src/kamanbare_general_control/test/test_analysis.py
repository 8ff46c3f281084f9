"""The analysis definitions, on signals whose answers are known."""

import numpy as np
import pytest

from kamanbare_general_control.analysis import analyse, upward_crossings


def waves(lags, period=1.3, amp=(0.5, 0.4, 0.3, 0.2), duration=20.0, dt=1e-3, envelope=None):
    t = np.arange(0.0, duration, dt)
    h = np.column_stack([a * np.sin(2 * np.pi * (t / period - lag)) for a, lag in zip(amp, lags)])
    if envelope is not None:
        h = h * envelope(t)[:, None]
    return t, h


def test_period_amplitude_and_lags_of_known_waves():
    t, h = waves((0.0, 0.5, 0.75, 0.25))
    r = analyse(t, h)
    assert r.oscillating
    assert r.period == pytest.approx(1.3, rel=1e-4)
    np.testing.assert_allclose(r.amplitude, (0.5, 0.4, 0.3, 0.2), rtol=1e-3)
    np.testing.assert_allclose(r.phase_lags, (0.0, 0.5, 0.75, 0.25), atol=1e-3)
    assert r.transient_time == 0.0


def test_transient_is_when_peaks_settle_within_five_percent():
    # amplitude grows as 1 - exp(-t / 2): within 5 % after t = 2 ln 20 = 5.99 s
    t, h = waves((0.0, 0.5, 0.75, 0.25), period=1.0, envelope=lambda t: 1.0 - np.exp(-t / 2.0), duration=30)
    r = analyse(t, h)
    # the settled cycle is the first whose peak (a quarter period in) is above 95 %
    assert 5.0 <= r.transient_time <= 6.0


def test_transient_waits_for_phase_lags():
    t = np.arange(0, 30, 1e-3)
    lag2 = 0.5 - 0.3 * np.exp(-t / 3.0)  # drifts towards 0.5; within 0.02 after 3 ln 15 = 8.1 s
    h = np.column_stack([np.sin(2 * np.pi * t), np.sin(2 * np.pi * (t - lag2))])
    r = analyse(t, h)
    assert 7.0 <= r.transient_time <= 9.0
    assert r.phase_lags[1] == pytest.approx(0.5, abs=0.01)


def test_silence_is_not_an_oscillation():
    t = np.arange(0, 10, 1e-3)
    r = analyse(t, np.zeros((len(t), 4)))
    assert not r.oscillating
    assert 'fewer than 3 cycles' in r.summary()


def test_upward_crossings_interpolate():
    t = np.array([0.0, 1.0, 2.0])
    x = np.array([-1.0, 3.0, 4.0])
    np.testing.assert_allclose(upward_crossings(t, x), [0.25])
