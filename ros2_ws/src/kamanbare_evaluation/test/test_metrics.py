"""The run metrics (kamanbare_evaluation.metrics) on synthetic series with known answers."""

import math

import pytest

from kamanbare_evaluation import metrics as m

UP = (0.0, -math.sqrt(0.5), 0.0, math.sqrt(0.5))      # body x axis pointing up (+z): on a wall, head up
FLAT = (0.0, 0.0, 0.0, 1.0)                           # body x axis along world +x


def odom_of(fn, t_end, dt=0.02, q=UP):
    """[(t, x, y, z, q)] with (x, y, z) = fn(t)."""
    n = int(round(t_end / dt)) + 1
    return [(k * dt, *fn(k * dt), q) for k in range(n)]


def status_of(*rows):
    """Mission Control statuses from (t, state, velocity)."""
    return [{'stamp': t, 'state': s, 'velocity_mps': v, 'reason': ''} for t, s, v in rows]


def test_forward_axis():
    assert m.forward_axis(FLAT) == pytest.approx([1, 0, 0])
    assert m.forward_axis(UP) == pytest.approx([0, 0, 1])


def test_a_drop_faster_than_the_gait_is_a_fall_and_a_slow_descent_is_not():
    # climbs at 0.02 m/s for 10 s, free fall from 0.7 m to the ground (z = 0.1), lies there, a bounce
    def z(t):
        if t < 10.0:
            return 0.5 + 0.02 * t
        fall = 0.7 - 0.5 * 9.81 * (t - 10.0) ** 2
        return max(0.1, fall) + (0.02 if 10.5 < t < 10.6 else 0.0)
    ev = m.falls(odom_of(lambda t: (0.0, 0.0, z(t)), 15.0))
    assert len(ev) == 1
    assert ev[0]['t'] == pytest.approx(10.0 - m.FALL_WINDOW_S, abs=0.2)
    assert ev[0]['from_m'] == pytest.approx(0.7, abs=0.01) and ev[0]['to_m'] == pytest.approx(0.1)
    # descending at 0.2 m/s (the fastest command) for 10 s: no fall
    assert m.falls(odom_of(lambda t: (0.0, 0.0, 3.0 - 0.2 * t), 10.0)) == []


def test_two_separate_drops_are_two_falls():
    def z(t):
        return 1.0 if t < 2 else 0.8 if t < 6 else 0.6      # two 0.2 m steps, 4 s apart
    assert len(m.falls(odom_of(lambda t: (0, 0, z(t)), 10.0))) == 2


def test_gripping_claws_and_slips():
    claws = [(0.0, {'claw1': 0, 'claw2': 0, 'claw3': 0, 'claw4': 0}),      # on the ground: not yet on bark
             (1.0, {'claw1': 1, 'claw2': 1, 'claw3': 0, 'claw4': 0}),
             (2.0, {'claw1': 1, 'claw2': 1, 'claw3': 1, 'claw4': 1}),
             (3.0, {'claw1': 2, 'claw2': 1, 'claw3': 1, 'claw4': 1}),      # claw1 slips
             (3.1, {'claw1': 2, 'claw2': 1, 'claw3': 1, 'claw4': 1}),      # still slipped: same slip
             (4.0, {'claw1': 0, 'claw2': 1, 'claw3': 1, 'claw4': 1}),
             (5.0, {'claw1': 2, 'claw2': 1, 'claw3': 1, 'claw4': 1})]      # and again
    assert m.min_gripping_claws(claws) == 2
    assert m.slips(claws) == {'claw1': 2, 'claw2': 0, 'claw3': 0, 'claw4': 0}
    fell = claws + [(6.0, {'claw1': 2, 'claw2': 2, 'claw3': 0, 'claw4': 0})]
    assert m.min_gripping_claws(fell) == 0
    assert m.min_gripping_claws([(0.0, {'claw1': 0, 'claw2': 0})]) is None    # never on bark
    # letting go of the bark on purpose at the end (a dismount) is not counted; a fall before it is
    dismount = status_of((5.5, 'dismounting', -0.05))
    assert m.min_gripping_claws(fell, dismount) == 2
    assert m.min_gripping_claws(fell, [{'stamp': 5.5, 'state': 'descending', 'reason': 'dismount command'}]) == 2
    assert m.min_gripping_claws(fell, status_of((6.5, 'dismounting', -0.05))) == 0


def test_climb_and_descent_speeds_from_the_mission_states():
    # 10 s standing, 20 s climbing at 0.03 m/s, 10 s holding, 10 s descending at 0.05 m/s
    def z(t):
        return 0.5 + 0.03 * min(max(t - 10, 0), 20) - 0.05 * min(max(t - 40, 0), 10)
    odom = odom_of(lambda t: (0.0, 0.0, z(t)), 55.0)
    status = status_of((0, 'idle', 0), (10, 'climbing', 0.05), (30, 'holding', 0), (40, 'descending', -0.05),
                       (50, 'idle', 0))
    s = m.speeds(odom, status)
    assert s['climb_speed_mps'] == pytest.approx(0.03)
    assert s['descent_speed_mps'] == pytest.approx(0.05)
    assert s['body_lengths_per_s'] == pytest.approx(0.03 / m.BODY_LENGTH_M)
    out = m.compute(odom, [], status, [])
    assert out['height_gain_m'] == pytest.approx(z(55.0) - z(0.0))
    assert m.speeds(odom, status_of((0, 'idle', 0)))['climb_speed_mps'] is None


def test_walking_speed_in_body_lengths_on_flat_ground():
    odom = odom_of(lambda t: (0.07 * t, 0.0, 0.13), 20.0, q=FLAT)
    s = m.speeds(odom, status_of((0, 'climbing', 0.1), (20, 'holding', 0)))
    assert s['climb_speed_mps'] == pytest.approx(0.0)
    assert s['body_lengths_per_s'] == pytest.approx(0.25)


def test_stalls_need_a_command_no_progress_and_are_unreported_without_a_general_control_report():
    # commanded up from t=5; climbs until 10, then no progress until 30, then climbs again
    def z(t):
        return 0.5 + 0.02 * (min(max(t - 5, 0), 5) + max(t - 30, 0))
    odom = odom_of(lambda t: (0.0, 0.0, z(t)), 40.0)
    status = status_of((0, 'idle', 0), (5, 'climbing', 0.05))
    ev = m.stalls(odom, status, [])
    assert len(ev) == 1
    assert ev[0]['t'] == pytest.approx(10.0, abs=0.6) and ev[0]['end_t'] == pytest.approx(30.5, abs=0.6)
    assert ev[0]['reported'] is False
    assert m.compute(odom, [], status, [])['stalls_unreported'] == 1
    # a General Control WARN during it explains it; another node's WARN does not
    reported = m.stalls(odom, status, [(20.0, 'general_control: support', 1, 'searching')])
    assert reported[0]['reported'] is True
    other = m.stalls(odom, status, [(20.0, 'sim: lockstep', 1, 'late')])
    assert other[0]['reported'] is False
    # not commanded to move (holding): standing still is no stall
    assert m.stalls(odom, status_of((0, 'idle', 0), (5, 'climbing', 0.05), (10.1, 'holding', 0)), []) == []


def test_a_very_slow_command_needs_proportionally_less_progress():
    odom = odom_of(lambda t: (0.0, 0.0, 0.5 + 0.0008 * t), 30.0)    # 0.8 mm/s, commanded 1 mm/s: moving
    assert m.stalls(odom, status_of((0, 'climbing', 0.001)), []) == []
    # commanded 5 cm/s: stalled, each 1 cm taking 12.5 s (two stalls in 30 s, each ended by 1 cm of progress)
    assert len(m.stalls(odom, status_of((0, 'climbing', 0.05)), [])) == 2


def test_sliding_back_while_commanded_forward_is_no_progress():
    odom = odom_of(lambda t: (0.0, 0.0, 1.0 - 0.01 * t), 20.0)     # slides down 1 cm/s, commanded up
    ev = m.stalls(odom, status_of((0, 'climbing', 0.05)), [])
    assert len(ev) == 1 and ev[0]['t'] == pytest.approx(0.0)
    # the same motion commanded downwards is progress
    assert m.stalls(odom, status_of((0, 'descending', -0.05)), []) == []


def test_compute_has_every_field_and_relative_times():
    odom = odom_of(lambda t: (0.0, 0.0, 0.5), 2.0)
    out = m.compute([(t + 100, *r) for t, *r in odom], [], [], [], t0=100.0)
    assert set(out) >= {'falls', 'min_gripping_claws', 'slips', 'stalls_unreported', 'height_gain_m',
                        'climb_speed_mps', 'descent_speed_mps', 'body_lengths_per_s'}
    assert out['falls'] == 0 and out['slips'] == 0 and out['stalls_unreported'] == 0
    assert out['min_gripping_claws'] is None and out['climb_speed_mps'] is None


def test_mission_truth_inspections_at_the_true_height_pass_and_elsewhere_fail():
    # climbs 0.02 m/s from z = 0.5; two samples tagged right, one tagged 0.28 m while the robot is at 0.10 m
    odom = odom_of(lambda t: (0.0, 0.0, 0.5 + 0.02 * t), 20.0)
    good = [{'stamp': 5.0, 'height_m': 0.101}, {'stamp': 10.0, 'height_m': 0.19}]
    rows = m.inspection_heights(odom, good)
    assert [r['ok'] for r in rows] == [True, True]
    assert rows[0]['true_height_m'] == pytest.approx(0.10, abs=1e-6)
    assert m.mission_verdict(True, 0, rows) == (True, [])
    bad = m.inspection_heights(odom, good + [{'stamp': 5.0, 'height_m': 0.28}, {'stamp': 'x', 'height_m': 1.0},
                                            {'stamp': 99.0, 'height_m': 0.1}])
    assert len(bad) == 3 and not bad[2]['ok'] and bad[2]['tolerance_m'] == pytest.approx(0.07, abs=1e-6)
    ok, why = m.mission_verdict(True, 0, bad)
    assert ok is False and len(why) == 1 and '0.280 m' in why[0] and '0.100 m' in why[0]


def test_mission_truth_a_fall_or_a_failed_step_fails_and_no_mission_is_none():
    ok, why = m.mission_verdict(True, 1, [])
    assert ok is False and 'fell 1' in why[0]
    ok, why = m.mission_verdict(False, 0, [])
    assert ok is False and 'step' in why[0]
    assert m.mission_verdict(None, 3, []) == (None, [])
    assert m.mission_verdict(True, None, None, checked=False) == (True, [])


def test_report_mission_ok_follows_the_ground_truth(tmp_path):
    """write_report, shared by the graph run and --offline: the steps said ok, the robot fell."""
    from kamanbare_evaluation.offline import Recording
    from kamanbare_evaluation.report import write_report

    def z(t):
        return 0.5 + 0.02 * t if t < 10.0 else max(0.1, 0.7 - 0.5 * 9.81 * (t - 10.0) ** 2)
    rec = Recording(odom=odom_of(lambda t: (0.0, 0.0, z(t)), 15.0),
                    samples=[{'stamp': 12.0, 'height_m': 0.2}])
    s = write_report(rec, tmp_path, {'mission_ok': True, 'mission_steps_ok': True, 'arguments': {'world': 'wall'}},
                     log=lambda *_: None)
    assert s['mission_steps_ok'] is True and s['mission_ok'] is False
    assert any('fell' in r for r in s['mission_failed_because'])
    assert any('inspection' in r for r in s['mission_failed_because'])
    on_flat = write_report(Recording(odom=odom_of(lambda t: (0.05 * t, 0.0, 0.1), 10.0, q=FLAT),
                                     samples=[{'stamp': 5.0, 'height_m': 0.1}]), tmp_path,
                           {'mission_ok': True, 'arguments': {'world': 'flat'}}, log=lambda *_: None)
    assert on_flat['mission_ok'] is True and 'flat' in on_flat['mission_truth']['inspection_heights']
