"""Motor-board logic without ROS: PID, anti-windup, switches, references, enable, watchdog."""

import numpy as np
import pytest

from kamanbare_actuators.boards import INDEX, IS_CLAW, BoardParams, MotorBoards
from kamanbare_description.names import CHANNELS

LOWER = np.where(IS_CLAW, 0.0, -1.0)
UPPER = np.where(IS_CLAW, 1.2, 1.0)
DT = 0.005


def boards(**kw):
    return MotorBoards(LOWER, UPPER, BoardParams(**kw))


def test_proportional_direction_and_saturation():
    b = boards()
    b.set_references(['j11', 'j12'], [0.02, -0.9], 0.0)
    d = b.update(0.0, np.zeros(16))
    i, j = INDEX['j11'], INDEX['j12']
    assert d[i] == pytest.approx(b.kp[i] * 0.02)
    assert d[j] == -1.0  # saturated at the PWM range
    assert np.all(np.abs(d) <= 1.0)


def test_integral_removes_a_constant_disturbance_and_does_not_wind_up():
    b = boards()
    i = INDEX['j21']
    b.set_references(['j21'], [0.1], 0.0)
    pos = np.zeros(16)
    # a plant that only moves with duty above 0.2 (static friction): P alone would stall short
    for k in range(2000):
        b.set_references(['j21'], [0.1], k * DT)
        d = b.update(k * DT, pos)
        pos[i] += max(0.0, d[i] - 0.2) * 5.0 * DT
    assert pos[i] == pytest.approx(0.1, abs=0.002)
    assert abs(b.ki[i] * b.integral[i]) <= b.i_limit[i] + 1e-12
    # held hard against a large error for a long time the integral stays bounded
    for k in range(2000):
        b.set_references(['j21'], [0.9], 10.0 + k * DT)
        b.update(10.0 + k * DT, np.zeros(16))
    assert abs(b.ki[i] * b.integral[i]) <= b.i_limit[i] + 1e-12


def test_never_drives_into_a_closed_switch():
    b = boards()
    b.set_references(['j13', 'j23'], [0.9, -0.9], 0.0)
    sw = np.zeros(16)
    sw[INDEX['j13']] = 1.0    # upper end closed
    sw[INDEX['j23']] = 1.0    # upper end closed but we drive down: allowed
    d = b.update(0.0, np.zeros(16), sw)
    assert d[INDEX['j13']] == 0.0
    assert d[INDEX['j23']] < 0.0


def test_references_are_clamped_or_rejected_with_reasons():
    b = boards()
    problems = b.set_references(['j11', 'j12', 'bogus', 'j13'], [5.0, float('nan'), 0.0, 0.2], 0.0)
    assert any('j11' in p and 'clamped' in p for p in problems)
    assert any('j12' in p and 'rejected' in p for p in problems)
    assert any('bogus' in p for p in problems)
    assert b.ref[INDEX['j11']] == 1.0
    assert np.isnan(b.ref[INDEX['j12']])  # kept its previous (none yet)
    b.update(0.0, np.full(16, 0.05))
    assert b.ref[INDEX['j12']] == 0.05     # ... so it holds the first measured posture
    assert b.ref[INDEX['claw1']] == 0.0    # and a closed claw keeps closing
    d = b.update(0.005, np.full(16, 0.0))  # and pulls back when the joint sags
    assert d[INDEX['j12']] > 0
    assert b.ref[INDEX['j13']] == 0.2
    assert b.rejected == 2 and b.clamped == 1
    assert b.set_references(['j11'], [0.1, 0.2], 0.0)[0].startswith('reference has')


def test_disabled_means_zero_pwm_on_joints_but_claws_hold():
    b = boards()
    b.set_references(list(CHANNELS), [0.5] * 16, 0.0)
    b.enabled = False
    d = b.update(0.0, np.zeros(16))
    assert np.all(d[~IS_CLAW] == 0.0)
    assert np.all(d[IS_CLAW] > 0.0)
    level, message, _ = b.board_status()[0]
    assert level == 1 and 'disabled' in message


def test_watchdog_holds_posture_keeps_claws_closed_and_resumes():
    b = boards(watchdog_timeout=0.1)
    refs = np.zeros(16)
    refs[INDEX['claw2']] = 1.0  # claw 2 open, the others closed
    b.set_references(list(CHANNELS), refs, 0.0)
    pos = np.full(16, 0.3)
    pos[IS_CLAW] = 0.05
    b.update(0.0, pos)
    b.update(0.2, pos)  # 0.2 s without references
    assert b.watchdog and b.watchdog_trips == 1
    assert b.hold[INDEX['j11']] == pytest.approx(0.3)  # the posture it had
    assert b.hold[INDEX['claw1']] == 0.0              # closed claws stay closed
    assert b.hold[INDEX['claw2']] == pytest.approx(0.05)
    d = b.update(0.205, pos)
    assert d[INDEX['j11']] == pytest.approx(0.0, abs=1e-9)  # holding: no error at the held posture
    assert b.board_status()[0][0] == 2
    b.set_references(list(CHANNELS), refs, 0.21)
    assert not b.watchdog
    d = b.update(0.21, pos)
    assert d[INDEX['j11']] < 0  # tracking the references (0) again


def test_bad_inputs():
    with pytest.raises(ValueError):
        MotorBoards(LOWER, LOWER)
    b = boards()
    with pytest.raises(ValueError, match='not finite or beyond the joint limits'):
        b.update(0.0, np.full(16, np.nan))          # a first frame without plausible readings: refused
    with pytest.raises(ValueError, match='16 angles'):
        b.update(0.0, np.zeros(15))


def test_implausible_potentiometer_readings_keep_the_last_good_one():
    """1e308 (or inf, NaN, beyond the end stops) is no reading: the last accepted one stands in, no overflow."""
    import warnings
    b = boards()
    pos = np.zeros(16)
    b.set_references(list(CHANNELS), np.zeros(16), 0.0)
    b.update(0.0, pos)
    d_good = b.update(0.005, pos).copy()
    for junk in (1e308, -1e308, np.inf, np.nan, 4.0):
        bad = pos.copy()
        bad[INDEX['j11']] = junk
        with warnings.catch_warnings():
            warnings.simplefilter('error')            # an overflow would be a RuntimeWarning
            d = b.update(0.01, bad)
        assert np.all(np.isfinite(d)) and np.all(np.isfinite(b.vel))
        assert d[INDEX['j11']] == pytest.approx(d_good[INDEX['j11']], abs=1e-6)
        assert b.pos[INDEX['j11']] == 0.0
    assert b.rejected_readings == 5
    assert b.board_status()[0][2]['rejected_readings'] == '5'
    assert 'j11' in b.last_problem
    assert b.set_references(['j11'] * 100, [0.0] * 100, 0.02)[0].endswith('oversized, ignored')
