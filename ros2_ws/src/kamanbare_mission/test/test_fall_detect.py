"""The fall detector: synthetic sensor streams, then real traces of the in-process closed loop."""

import functools
import importlib.util
import math
import pathlib
import sys

import numpy as np
import pytest

from kamanbare_mission.fall_detect import (
    DROPPING,
    FREE_FALL,
    GRAVITY,
    HOLDING,
    OPEN,
    SHUT,
    TUMBLING,
    FallDetector,
    FallParams,
    claw_state,
)

_spec = importlib.util.spec_from_file_location('fall_traces', pathlib.Path(__file__).with_name('fall_traces.py'))
ft = importlib.util.module_from_spec(_spec)
sys.modules.setdefault('fall_traces', ft)           # its dataclass needs the module registered
_spec.loader.exec_module(ft)

DT = 0.005
LEVEL = (0.0, 0.0, 0.0, 1.0)                                                     # body z up
ON_WALL = (0.0, -math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))              # pitched 90 degrees
GRIP = (0.27, 0.27, 0.27, 0.27)


def specific_force(q, a_world=(0.0, 0.0, 0.0)):
    """What an ideal accelerometer reads in the body frame for orientation q and acceleration a."""
    x, y, z, w = q
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return r.T @ (np.asarray(a_world) + np.array([0.0, 0.0, GRAVITY]))


def feed(det, t0, t1, q=LEVEL, a_world=(0.0, 0.0, 0.0), gyro=(0.0, 0.0, 0.0), claws=None, orientation=True):
    """Feed readings from t0 to t1 (exclusive); returns the first verdict."""
    t = t0
    while t < t1 - 1e-9:
        if claws is not None:
            det.update_claws(t, claws)
        v = det.update_imu(t, specific_force(q, a_world), gyro, q if orientation else None)
        if v is not None:
            return v
        t = round(t + DT, 9)
    return None


# ---- synthetic streams ---------------------------------------------------------------------------
def test_standing_at_any_attitude_and_a_slow_90_degree_pitch_up_are_not_falls():
    det = FallDetector()
    assert feed(det, 0.0, 1.0, LEVEL) is None
    assert feed(det, 1.0, 2.0, ON_WALL, claws=GRIP) is None
    # a mount-like pitch from level to vertical in 1 s (1.6 rad/s), front claws holding, rear ones shut
    det = FallDetector()
    t, rate = 0.0, (math.pi / 2) / 1.0
    while t < 1.0:
        ang = rate * t
        q = (0.0, -math.sin(ang / 2), 0.0, math.cos(ang / 2))
        det.update_claws(t, (0.27, 0.27, 0.0, 0.0))
        assert det.update_imu(t, specific_force(q), (0.0, -rate, 0.0), q) is None
        t = round(t + DT, 9)
    assert not det.fallen


def test_free_fall_is_found_within_its_window_and_latched():
    det = FallDetector()
    assert feed(det, 0.0, 1.0, ON_WALL, claws=GRIP) is None
    v = feed(det, 1.0, 2.0, ON_WALL, a_world=(0.0, 0.0, -GRAVITY), claws=GRIP, orientation=False)
    assert v is not None and v.cause == FREE_FALL
    assert 1.0 < v.t <= 1.0 + det.p.free_fall_window_s + 2 * DT
    assert v.reason.startswith('fall detected: free fall') and '4 holding' in v.reason
    # latched: a calm reading later does not clear it; reset does
    assert det.update_imu(3.0, specific_force(LEVEL), (0, 0, 0)) is v and det.fallen
    det.reset()
    assert not det.fallen and det.verdict is None


def test_tumbling_needs_a_net_rotation_and_the_limit_depends_on_the_claws():
    # rocking back and forth at 4 rad/s (a trot's stumble) is not a fall: the net rotation stays small
    det = FallDetector()
    t = 0.0
    for k in range(200):
        w = 4.0 if (k // 10) % 2 == 0 else -4.0
        assert det.update_imu(t, specific_force(LEVEL), (w, 0.0, 0.0)) is None
        t += DT
    # a steady 2 rad/s turn: 0.4 rad per 0.2 s, below the on-the-feet limit (0.6), above the bark one (0.35)
    det = FallDetector()
    assert feed(det, 0.0, 1.0, LEVEL, gyro=(2.0, 0.0, 0.0), orientation=False) is None
    det = FallDetector()
    assert feed(det, 0.0, 0.5, ON_WALL, claws=GRIP) is None
    v = feed(det, 0.5, 1.5, ON_WALL, gyro=(2.0, 0.0, 0.0), claws=GRIP, orientation=False)
    assert v is not None and v.cause == TUMBLING and 'on bark' in v.reason


def test_dropping_uses_the_orientation_and_lower_limits_once_support_is_lost():
    # 0.25 g downward for 0.3 s: 0.74 m/s gained, mean specific force 0.75 g (not free fall)
    down = (0.0, 0.0, -0.25 * GRAVITY)
    det = FallDetector()
    assert feed(det, 0.0, 1.0, LEVEL, a_world=down) is None          # on the feet: limit 0.8 m/s
    det = FallDetector()
    assert feed(det, 0.0, 1.0, ON_WALL, a_world=down, orientation=False, claws=GRIP) is None   # no orientation
    det = FallDetector()
    assert feed(det, 0.0, 0.5, ON_WALL, claws=GRIP) is None
    v = feed(det, 0.5, 1.5, ON_WALL, a_world=down, claws=GRIP)
    assert v is not None and v.cause == DROPPING and 0.45 < v.details['drop_mps'] < 0.8
    # support lost (one claw left holding): a gentler drop, 0.12 g, is enough
    det = FallDetector()
    assert feed(det, 0.0, 0.5, ON_WALL, claws=GRIP) is None
    v = feed(det, 0.5, 1.5, ON_WALL, a_world=(0.0, 0.0, -0.12 * GRAVITY), claws=(0.27, 1.2, 0.0, 1.2))
    assert v is not None and v.cause == DROPPING and 'support lost' in v.reason
    assert '1 holding, 1 shut on nothing, 2 open' in v.reason


def test_claw_states_and_on_bark_evidence():
    p = FallParams()
    # the bark stops a claw anywhere up to its open angle (0.8 rad): only fully open is open
    assert [claw_state(a, p) for a in (0.0, 0.05, 0.27, 0.8, 1.2)] == [SHUT, SHUT, HOLDING, HOLDING, OPEN]
    assert claw_state(0.27, p, lower_switch=True) == SHUT
    det = FallDetector()
    # claws passing through the band together (a trot's diagonal pair) for less than bark_confirm_s
    for k in range(int(0.1 / DT)):
        det.update_claws(k * DT, (0.2, 0.2, 0.0, 1.2))
    assert not det.on_bark(0.1)
    for k in range(int(0.5 / DT)):
        det.update_claws(0.2 + k * DT, GRIP)
    assert det.on_bark(0.7) and not det.unsupported(0.7)
    det.update_claws(0.7, (1.2, 0.0, 0.27, 1.2))
    assert det.unsupported(0.7)
    assert not det.on_bark(0.7 + p.bark_memory_s + 0.1)       # the memory runs out


def test_bad_input_is_counted_never_a_crash_and_gaps_restart_the_windows():
    det = FallDetector()
    assert det.update_imu(0.0, (math.nan, 0, 9.8), (0, 0, 0)) is None
    assert det.update_imu(0.0, (0, 9.8), (0, 0, 0)) is None
    assert det.update_imu('x', (0, 0, 9.8), (0, 0, 0)) is None
    assert det.update_imu(0.0, (0, 0, 9.8), None) is None
    det.update_claws(0.0, (0.1, 0.2))
    det.update_claws(0.0, ('a', 0, 0, 0))
    det.update_claws('soon', GRIP)
    assert det.rejected == 7 and det.readings == 0
    assert det.update_imu(0.0, (0, 0, 9.8), (0, 0, 0), orientation=(0, 0, 0, 0)) is None   # bad quaternion: ignored
    # readings 0.2 s apart never make a window: a sparse stream delays a verdict, never one from one reading
    for k in range(10):
        assert det.update_imu(0.2 * (k + 1), (0, 0, 0), (0, 0, 0)) is None
    # a repeated stamp is ignored, time going backwards restarts
    det = FallDetector()
    feed(det, 0.0, 0.05, LEVEL, a_world=(0, 0, -GRAVITY))
    n = det.rejected
    det.update_imu(0.045, (0, 0, 0), (0, 0, 0))
    assert det.rejected == n + 1
    assert feed(det, 0.0, 0.08, LEVEL, a_world=(0, 0, -GRAVITY)) is None          # restarted: window not full yet



def test_lost_readings_of_a_vibrating_body_never_make_a_fall():
    """A body held still on the wall, its velocity jittering by 0.04 m/s between readings (as the sim's
    contact solver makes it on bark): single readings swing by about 1 g. Lost readings must not turn
    that into a fall."""
    rng = np.random.default_rng(5)
    v = rng.normal(0.0, 0.04, (2001, 3))
    acc = np.diff(v, axis=0) / DT                            # what the sim's IMU differentiates
    patterns = {'none lost': np.zeros(2000, bool), 'one in 7 lost': np.arange(2000) % 7 == 1,
                'a random third lost': rng.random(2000) < 1 / 3,
                'bursts of 2 to 7 lost': np.zeros(2000, bool)}
    for start in rng.integers(0, 2000, 50):
        patterns['bursts of 2 to 7 lost'][start:start + rng.integers(2, 8)] = True
    for name, lost in patterns.items():
        det = FallDetector()
        for k in range(2000):
            t = round(k * DT, 9)
            det.update_claws(t, GRIP)
            if lost[k]:
                continue
            assert det.update_imu(t, specific_force(ON_WALL, acc[k]), (0.0, 0.0, 0.0), ON_WALL) is None, name
        assert abs(det.lost - lost[1:].sum()) <= max(2, 0.02 * lost.sum()), name      # counted from the stamps
    # a stream losing a third of its readings never has a complete window: a free fall makes no verdict ...
    det = FallDetector()
    for k in range(200):
        det.update_claws(k * DT, GRIP)
        if not patterns['a random third lost'][k]:
            f = specific_force(ON_WALL, (0, 0, -GRAVITY if k >= 100 else 0.0))
            assert det.update_imu(k * DT, f, (0, 0, 0), ON_WALL) is None
    # ... until the stream is complete again
    v = feed(det, 1.0, 1.2, ON_WALL, a_world=(0, 0, -GRAVITY), claws=GRIP)
    assert v is not None and v.t <= 1.0 + det.p.free_fall_window_s + 2 * DT


def test_jittery_stamps_still_make_complete_windows():
    """An IMU whose stamps jitter (+-1.5 ms around 5 ms, some readings 1 ms apart): its windows count
    as complete, nothing counts as lost, and a free fall is found as with exact stamps."""
    rng = np.random.default_rng(2)
    det = FallDetector()
    t, k = 0.0, 0
    while t < 1.2:
        det.update_claws(t, GRIP)
        a_world = (0.0, 0.0, -GRAVITY) if t >= 1.0 else (0.0, 0.0, 0.0)
        v = det.update_imu(t, specific_force(ON_WALL, a_world), (0.0, 0.0, 0.0), ON_WALL)
        if v is not None:
            break
        k += 1
        t += 0.001 if k % 17 == 0 else DT + rng.uniform(-0.0015, 0.0015)
    assert v is not None and v.cause in (FREE_FALL, DROPPING) and 1.0 < v.t <= 1.0 + 0.1 + 2 * DT
    assert det.lost <= 2


def test_parameters_are_validated():
    for bad in (dict(free_fall_g_feet=-1.0), dict(free_fall_g_bark=0.9, free_fall_g_unsupported=0.5),
                dict(turn_window_s=math.inf), dict(drop_speed_bark_mps=1.0), dict(shut_max_rad=0.95),
                dict(bark_min_claws=5), dict(min_samples=1), dict(turn_limit_bark_rad=1.0)):
        with pytest.raises(ValueError):
            FallDetector(FallParams(**bad))


# ---- real traces of the in-process closed loop ---------------------------------------------------
NORMAL, FALLS, OPEN_AT = ft.NORMAL, ft.FALLS, ft.OPEN_AT


@functools.lru_cache(maxsize=None)
def _trace(table, name):
    return ft.scenario_trace(table, name)


@pytest.mark.parametrize('name', list(NORMAL))
def test_no_fall_reported_in_normal_runs(name):
    trace = _trace('normal', name)
    assert trace.fall_onset() is None, f'{name}: the robot really fell (ground truth): not a normal run'
    det = FallDetector()
    verdict = ft.detect(trace, det)
    assert verdict is None, f'{name}: {verdict.reason} at {verdict.t:.3f} s'
    assert det.readings == len(trace.t)


@pytest.mark.parametrize('name', list(ft.GAIT_FALLS))
def test_falls_of_the_gait_itself_are_detected_when_they_happen(name):
    trace = _trace('gait', name)
    onset = trace.fall_onset()
    verdict = ft.detect(trace, FallDetector())
    if onset is None:
        pytest.skip(f'{name}: the present controller does not fall there (ground truth)'
                    + (f'; a drop it caught was reported at {verdict.t:.2f} s' if verdict else ''))
    assert verdict is not None, f'{name}: fall at {onset:.3f} s not detected'
    assert verdict.t <= onset + 0.2, (name, onset, verdict.t, verdict.reason)


@pytest.mark.parametrize('name', list(FALLS))
def test_falls_are_detected_within_0_2_s_of_the_ground_truth_onset(name):
    trace = _trace('falls', name)
    onset = trace.fall_onset()
    assert onset is not None and onset >= OPEN_AT, f'{name}: no fall after the claws opened (ground truth)'
    verdict = ft.detect(trace, FallDetector())
    assert verdict is not None, f'{name}: fall at {onset:.3f} s not detected'
    assert OPEN_AT <= verdict.t <= onset + 0.2, (name, onset, verdict.t, verdict.reason)
    assert verdict.reason.startswith('fall detected: ') and 'claws: ' in verdict.reason
