"""The dismount sequence (ROS-free): the ground probe, the plan, the stage order, the claw rule, failures."""

import numpy as np
import pytest

from kamanbare_description.kinematics import LegGeometry, forward, inverse
from kamanbare_general_control import dismounting as D
from kamanbare_general_control.climbing import body_to_hip, hip_to_body

G = LegGeometry()
DT = 0.02      # the sequence's own timing is in seconds; a coarse tick keeps the test quick
HUG = 0.08


def climbing_positions(lateral=0.14):
    """The climbing posture: every foot beside its hip, ``lateral`` outward, HUG below the body."""
    q1, q2, q3 = inverse(np.zeros(4), np.full(4, lateral), np.full(4, -HUG), G)
    pos = np.zeros(16)
    pos[0::4], pos[1::4], pos[2::4] = q1, q2, q3
    return pos


def with_ground(ref, ground_x):
    """Joint sensors of a leg that follows its references except where the ground (base_link x =
    ``ground_x``, the surface's foot) stops the foot."""
    pos = np.array(ref, float)
    q = np.column_stack([pos[0::4], pos[1::4], pos[2::4]])
    body = hip_to_body(np.column_stack(forward(q[:, 0], q[:, 1], q[:, 2], G)), G)
    low = body[:, 0] < ground_x + G.foot_radius
    if np.any(low):
        body[low, 0] = ground_x + G.foot_radius
        h = body_to_hip(body, G)
        a, b, c = inverse(h[:, 0], h[:, 1], h[:, 2], G)
        pos[0::4][low], pos[1::4][low], pos[2::4][low] = a[low], b[low], c[low]
    return pos


class Claws:
    """A claw grips once closed, except after its leg was released (off the bark from then on)."""

    def __init__(self):
        self.released = set()

    def __call__(self, seq):
        if seq.stage.startswith('release'):
            self.released.add(int(seq.stage[-1]) - 1)
        if seq.stage == 'sit':
            self.released.update(range(4))
        return [seq.claw_cmd[k] == 0.0 and k not in self.released for k in range(4)]


def run(seq, pos, until, ground_x, claws=None, t=0.0, trace=None):
    claws = claws or Claws()
    while t < until and seq.state == 'running':
        g = claws(seq)
        ref = seq.update(t, pos, g, [False] * 4)
        if trace is not None:
            trace.append((t, seq.stage, sum(g)))
        pos = with_ground(ref, ground_x)
        t += DT
    return t, pos


def test_needs_four_gripping_claws():
    seq = D.Dismounting(geometry=G)
    seq.start(0.0, climbing_positions(), [True, True, False, True])
    assert seq.state == 'failed'
    assert 'four gripping claws' in seq.report and 'claws closed' in seq.report
    assert not np.any(seq.claw_cmd)


def test_the_probe_finds_the_ground_and_plans_the_foot_places():
    seq = D.Dismounting(geometry=G)
    seq.start(0.0, climbing_positions(), [True] * 4)
    assert seq.stage == 'probe LEG3' and seq.claw_cmd[2] > 0 and not np.any(seq.claw_cmd[[0, 1, 3]])
    ground_x = -0.18                  # the ground 4 cm below the body's rear edge (x = -0.14)
    t, pos = 0.0, climbing_positions()
    while seq.state == 'running' and seq.stage.startswith('probe') and t < 30.0:
        ref = seq.update(t, pos, [True, True, False, True], [False] * 4)
        pos = with_ground(ref, ground_x)
        t += DT
    texts = [x for _t, x in seq.log]
    found = [x for x in texts if x.startswith('ground found')]
    assert found, texts
    assert seq.ground[0] == pytest.approx(ground_x, abs=0.004)     # by touch, within the block judgement
    assert any(x.startswith('dismount plan') for x in texts)
    assert seq.stage == 'step LEG3'
    # the places are on the surface plane (HUG below the body) and within the legs' reach
    assert np.allclose(seq.places[:, 2], -HUG, atol=0.01)
    assert seq._targets_within_limits(seq.places)


def test_no_ground_within_reach_stops_and_says_descend_further():
    seq = D.Dismounting(D.MountParams(probe_depth=0.05), geometry=G)
    seq.start(0.0, climbing_positions(), [True] * 4)
    t, pos = 0.0, climbing_positions()
    while seq.state == 'running' and t < 30.0:
        ref = seq.update(t, pos, [True, True, False, True], [False] * 4)
        pos = ref
        t += DT
    assert seq.state == 'failed'
    assert 'no ground within 0.05 m' in seq.report and 'descend further' in seq.report
    assert not np.any(seq.claw_cmd)
    assert seq.status() == seq.report


def test_the_whole_sequence_in_order_three_claws_until_the_rear_is_released():
    seq = D.Dismounting(geometry=G)
    seq.start(0.0, climbing_positions(), [True] * 4)
    trace = []
    run(seq, climbing_positions(), 400.0, -0.18, trace=trace)
    assert seq.state == 'done', seq.report
    assert seq.status() == D.DONE
    order = []
    for _t, stage, _n in trace:
        if not order or order[-1] != stage:
            order.append(stage)
    main = [s for s in order if not s.startswith('step') and s != 'done']
    assert main == ['probe LEG3', 'tilt', 'release LEG3', 'release LEG4', 'push_off', 'release LEG2',
                    'release LEG1', 'sit']
    assert 'step LEG3' in order                       # the probing foot always goes back onto the bark
    # until the rear claws open, at least three claws grip at every tick
    before = [n for _t, stage, n in trace if stage.startswith(('probe', 'step', 'tilt'))]
    assert min(before) >= 3
    # it ends standing: every joint at the standing pose, claws closed
    assert np.allclose(seq.references().reshape(4, 4)[:, :3], 0.0, atol=1e-6)
    assert not np.any(seq.claw_cmd)


def test_stop_holds_the_posture_with_claws_closed():
    seq = D.Dismounting(geometry=G)
    seq.start(0.0, climbing_positions(), [True] * 4)
    run(seq, climbing_positions(), 0.3, -0.18)
    seq.abort(0.3, 'stopped by command')
    assert seq.state == 'failed' and 'stopped by command' in seq.report and not np.any(seq.claw_cmd)


def accel_at(pitch_deg):
    """The imu's specific force (base_link) at rest with the body pitched nose up by ``pitch_deg``."""
    a = np.radians(pitch_deg)
    return 9.81 * np.array([np.sin(a), 0.0, np.cos(a)])


def run_to(seq, stage, ground_x=-0.18, claws=None, t=0.0, pos=None, accel=None, until=400.0):
    claws = claws or Claws()
    pos = climbing_positions() if pos is None else pos
    while t < until and seq.state == 'running' and seq.stage != stage:
        if accel is not None:
            seq.observe_imu(t, accel)
        ref = seq.update(t, pos, claws(seq), [False] * 4)
        pos = with_ground(ref, ground_x)
        t += DT
    return t, pos, claws


def test_the_imu_gives_the_pitch_and_the_vertical():
    seq = D.Dismounting(geometry=G)
    assert seq.up() is None and seq.pitch() is None
    seq.observe_imu(0.0, accel_at(60.0))
    assert seq.pitch() == pytest.approx(60.0, abs=1e-6)
    # low-passed: one reading far off moves it only part of the way
    seq.observe_imu(0.02, accel_at(0.0))
    assert 30.0 < seq.pitch() < 60.0


def test_the_front_claws_hold_while_the_imu_shows_the_body_too_steep():
    """The imu keeps showing 60 degrees (the body does not come down): the push-off is planned again from
    the measured posture up to PUSH_ROUNDS times, each one a nose-down turn about the rear edge and a move
    back from the wall; the front claws never open and the sequence stops with them closed."""
    seq = D.Dismounting(geometry=G)
    seq.start(0.0, climbing_positions(), [True] * 4)
    t, pos, claws = run_to(seq, 'push_off', accel=accel_at(60.0))
    assert seq.stage == 'push_off', seq.report
    up = seq.up()
    R = D._exp(seq.target_rot)
    assert float((R @ np.array([1.0, 0.0, 0.0])) @ up) < np.sin(np.radians(60.0))   # the nose goes down
    away = seq._wall_frame()[1]
    end = seq.target_origin + R @ D.REAR_EDGE
    assert float((end - D.REAR_EDGE) @ away) >= 0.0                          # the rear edge moves back
    assert abs(float((end - D.REAR_EDGE) @ up)) < 1e-9                       # along the ground
    opened = []
    while seq.state == 'running' and t < 400.0:
        seq.observe_imu(t, accel_at(60.0))
        ref = seq.update(t, pos, claws(seq), [False] * 4)
        opened.append(seq.claw_cmd[:2].any())
        pos = with_ground(ref, -0.18)
        t += DT
    assert seq.state == 'failed' and seq.report.startswith('dismount stopped at push_off'), seq.report
    assert 'front claws keep holding' in seq.report and 'claws closed' in seq.report
    assert not any(opened) and not np.any(seq.claw_cmd)
    assert 1 <= seq.pushes <= D.PUSH_ROUNDS


def test_sat_down_leaning_the_claws_stay_open_level_they_close():
    for pitch, done in ((40.0, False), (3.0, True)):
        seq = D.Dismounting(geometry=G)
        seq.start(0.0, climbing_positions(), [True] * 4)
        t, pos, claws = run_to(seq, 'sit')            # no imu until here: the push-off without it
        assert seq.stage == 'sit', seq.report
        while seq.state == 'running' and t < 400.0:
            seq.observe_imu(t, accel_at(pitch))
            ref = seq.update(t, pos, claws(seq), [False] * 4)
            pos = with_ground(ref, -0.18)
            t += DT
        if done:
            assert seq.state == 'done' and not np.any(seq.claw_cmd)
        else:
            assert seq.state == 'failed' and 'from level' in seq.report and 'claws left open' in seq.report
            assert np.all(seq.claw_cmd > 0)


def test_a_step_whose_claw_shuts_on_nothing_tries_again_at_its_place():
    """LEG4's claw shuts on nothing at its place (the end switch trips): the next try reaches for the same
    place again, and the sequence goes on once it grips there, three claws gripping all along."""
    seq = D.Dismounting(geometry=G)
    seq.start(0.0, climbing_positions(), [True] * 4)
    t, pos, claws = run_to(seq, 'step LEG4')
    assert seq.stage == 'step LEG4', seq.report
    first = seq.point.copy()
    tripped, aims = 0, []
    while seq.state == 'running' and seq.stage == 'step LEG4' and t < 400.0:
        g = claws(seq)
        trip = [False] * 4
        if seq.sub == 'close' and seq.tries == 0:
            g[3], trip[3] = False, True             # the first try: shut on nothing
            tripped += 1
        assert sum(g[:3]) == 3
        ref = seq.update(t, pos, g, trip)
        if seq.stage == 'step LEG4':
            aims.append(seq.point.copy())
        pos = with_ground(ref, -0.18)
        t += DT
    assert tripped and seq.state == 'running' and seq.stage != 'step LEG4', (seq.stage, seq.report)
    assert 3 in seq.held
    moved = [float(np.linalg.norm(a - first)) for a in aims]
    assert max(moved) < 1e-9                 # the retry aimed at the same place (reaching further in)


def test_the_controller_takes_the_imu_and_hands_it_to_a_running_dismount():
    from kamanbare_general_control.controller import ControllerParams, GeneralController
    from kamanbare_general_control.network import PRESETS
    ctl = GeneralController(PRESETS['paper-tuned'], params=ControllerParams(leg_mapping='foot', surface='bark'),
                            stand=True)
    assert ctl.mode == 'climbing' and not ctl.wants_imu
    assert not ctl.observe_imu(0.0, [np.nan, 0.0, 9.8])          # not finite
    assert not ctl.observe_imu(0.0, [0.0, 0.0, 0.3])             # free fall: nothing to tell the vertical by
    assert not ctl.observe_imu(0.0, [0.0, 9.8])                  # not a 3-vector
    assert ctl.accel is None
    assert ctl.observe_imu(0.0, accel_at(60.0)) and ctl.accel[1] == pytest.approx(accel_at(60.0))
    ctl.observe(0.0, climbing_positions(), np.zeros(16), np.zeros(16))
    ok, _why = ctl.start_transition('dismount', 0.0)
    assert ok and ctl.wants_imu                                   # waiting to start: the imu is of use now
    # the sequence itself gets the controller's last reading every tick
    ctl.dismount_pending = None
    ctl.transition = D.Dismounting(geometry=G)
    ctl.transition.start(0.0, climbing_positions(), [True] * 4)
    ctl.mode = 'dismounting'
    ctl.update(0.005)
    assert ctl.transition.pitch() == pytest.approx(60.0, abs=1e-6)
