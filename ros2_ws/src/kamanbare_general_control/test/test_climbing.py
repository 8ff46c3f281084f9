"""Foot path and claw coordination, without the sim."""

import numpy as np
import pytest

from kamanbare_general_control.climbing import (
    ClawCoordinator,
    ClawParams,
    FootPathParams,
    FootTracker,
    LegState,
    foot_path,
    leg_phases,
)

P = FootPathParams()


def test_foot_path_shape():
    theta = np.linspace(0, 1, 1001, endpoint=False)
    x, y, z = foot_path(theta, 0.05, P)
    stance = theta < P.duty_factor
    assert x[0] == pytest.approx(0.025) and x[stance][-1] == pytest.approx(-0.025, abs=1e-4)
    assert np.all(np.diff(x[stance]) < 0)           # stance sweeps back at constant speed
    assert np.allclose(np.diff(x[stance]), np.diff(x[stance])[0])
    assert np.all(z[stance] == -P.depth) and z[~stance].max() == pytest.approx(-P.depth + P.lift, abs=1e-4)
    assert np.all(y == P.lateral)


def test_stance_feet_move_alike_whatever_the_start_posture():
    tr = FootTracker(P)
    start = np.array([[0.01, 0.14, -0.12], [-0.02, 0.135, -0.118], [0.0, 0.14, -0.12], [0.015, 0.142, -0.121]])
    tr.capture(start)
    theta = np.array([0.1, 0.3, 0.5, 0.6])
    before = tr.feet.copy()
    tr.update(theta + 0.01, np.full(4, 0.05), np.zeros(4, bool), 0.01)
    moved = tr.feet - before
    np.testing.assert_allclose(moved, np.tile(moved[0], (4, 1)))  # one rigid translation
    assert moved[0, 0] == pytest.approx(-0.05 * 0.01 / P.duty_factor)


def test_swing_goes_from_liftoff_to_the_touchdown_target():
    tr = FootTracker(P)
    tr.capture(np.tile([-0.03, 0.13, -0.115], (4, 1)))
    heights = []
    for u in np.linspace(0.0, 1.0, 51):
        tr.update(np.full(4, u), np.full(4, 0.05), np.ones(4, bool), 0.0)
        heights.append(tr.feet[0, 2])
    # lands stride/2 ahead, at the lateral offset and depth of its last stance (same surface further on)
    np.testing.assert_allclose(tr.feet[0], [0.025, 0.13, -0.115], atol=1e-9)
    assert max(heights) == pytest.approx(-0.115 + P.lift, abs=1e-3)


def test_leg_phases():
    th = leg_phases(1.0, [1.0, 0.5, 0.25, 0.75], 1.0, 0.75)
    np.testing.assert_allclose(th, np.mod(np.array([0.0, 0.5, 0.75, 0.25]) - 0.125, 1.0))


def gripped(c, t, legs=(0, 1, 2, 3)):
    angle = np.array([0.28 if k in legs else 0.0 for k in range(4)])
    c.observe(t, angle, np.zeros(4), np.where(angle > 0, 0.0, -1.0))


DT = 0.05
NONE = np.zeros(4, bool)
LEG1 = np.array([True, False, False, False])


def test_claw_never_opens_with_too_few_grips():
    c = ClawCoordinator(ClawParams(settle_time=0.0))
    gripped(c, 0.0, legs=(0, 1, 3))        # LEG3 not gripping
    assert not c.step(0.0, DT, LEG1, 0.5, np.zeros(4))  # LEG1 due: only 2 others grip -> the gait waits
    assert c.state[0] == LegState.STANCE and c.claw_cmd[0] == 0.0
    gripped(c, 0.1)
    assert c.step(0.1, DT, LEG1, 0.5, np.zeros(4))      # the lift-off stayed due; now it goes
    assert c.state[0] == LegState.SWING and c.claw_cmd[0] > 0


def test_swing_runs_on_its_own_clock_then_waits_for_the_grip():
    c = ClawCoordinator(ClawParams(settle_time=0.0))
    gripped(c, 0.0)
    c.step(0.0, DT, LEG1, 0.5, np.zeros(4))
    t = 0.0
    while c.state[0] == LegState.SWING:
        t += DT
        c.step(t, DT, LEG1, 0.5, np.zeros(4))
    assert t == pytest.approx(0.5, abs=DT + 1e-9)
    assert c.state[0] == LegState.TOUCHDOWN and c.claw_cmd[0] == 0.0
    gripped(c, t + DT)
    assert c.step(t + DT, DT, NONE, 0.5, np.zeros(4))
    assert c.state[0] == LegState.STANCE


def test_missing_support_retries_then_stops_and_reports():
    c = ClawCoordinator(ClawParams(settle_time=0.0, max_tries=2, reopen_time=0.1))
    gripped(c, 0.0)
    c.step(0.0, DT, LEG1, 0.1, np.zeros(4))
    c.step(0.2, 0.2, LEG1, 0.1, np.zeros(4))          # the swing ends: touchdown, closing
    assert c.state[0] == LegState.TOUCHDOWN
    t = 0.4
    for _ in range(12):
        sw = np.array([-1.0, 0, 0, 0])                 # closed on nothing
        gripped(c, t, legs=(1, 2, 3))
        assert not c.step(t, 0.2, NONE, 0.1, sw)       # the gait waits
        t += 0.2
    assert c.state == [LegState.FAILED] * 4
    assert 'LEG1 after 2 tries' in c.report
    assert np.all(c.claw_cmd == 0.0)                   # every claw closed
    assert c.search_x[0] > 0 and c.search_depth[0] > 0  # it searched both ways


def test_a_slipped_claw_regrips():
    c = ClawCoordinator(ClawParams(settle_time=0.0, reopen_time=0.1))
    gripped(c, 0.0)
    assert c.gripping[2]
    gripped(c, 0.05, legs=(0, 1, 3))          # LEG3's claw closes further: it let go
    assert not c.step(0.05, DT, NONE, 0.5, np.zeros(4))
    assert c.state[2] == LegState.RETRY and c.slips == 1


def test_open_loop_follows_the_phase_without_waiting():
    c = ClawCoordinator(ClawParams())
    assert c.step(0.0, DT, LEG1, 0.1, np.zeros(4), gated=False)   # nobody grips: it opens anyway
    assert c.state[0] == LegState.SWING
    c.step(0.2, 0.2, LEG1, 0.1, np.zeros(4), gated=False)
    assert c.state[0] == LegState.STANCE                            # no waiting for a grip
