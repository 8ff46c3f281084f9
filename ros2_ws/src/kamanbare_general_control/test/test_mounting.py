"""The mount sequence (ROS-free): stages, sensor checks, failures, the straighten plan."""

import math

import numpy as np
import pytest

from kamanbare_description.kinematics import LegGeometry
from kamanbare_general_control import mounting as M
from kamanbare_general_control.climbing import body_to_hip

G = LegGeometry()
DT = 0.005


def stand_positions():
    return np.zeros(16)


def drive(seq, t, until, gripping=lambda t, seq: [False] * 4, tripped=lambda t, seq: [False] * 4, follow=True):
    """Step the sequence with sensors that follow its references exactly (nothing blocks a foot)."""
    pos = stand_positions()
    while t < until and seq.state == 'running':
        ref = seq.update(t, pos, gripping(t, seq), tripped(t, seq))
        if follow:
            pos = ref.copy()
        t += DT
    return t


def test_params_are_checked():
    with pytest.raises(ValueError, match='reach_speed'):
        M.MountParams(reach_speed=-1.0).validate()
    with pytest.raises(ValueError, match='max_tries'):
        M.MountParams(max_tries=0).validate()
    with pytest.raises(ValueError, match='step_ups'):
        M.MountParams(step_ups=()).validate()


def test_rear_up_then_the_first_front_leg_reaches_with_its_claw_open():
    seq = M.Mounting(geometry=G)
    seq.start(0.0, stand_positions())
    assert seq.stage == 'rear_up' and not np.any(seq.claw_cmd)
    t = drive(seq, 0.0, seq.p.rear_up_time + seq.p.settle_time - 0.05)
    assert seq.stage == 'rear_up'
    ref = seq.update(t, seq.references(), [False] * 4, [False] * 4)
    q = ref.reshape(4, 4)
    assert q[0, :3] == pytest.approx(M.REAR_UP_FRONT, abs=1e-6) and q[2, :3] == pytest.approx(M.REAR_UP_REAR, abs=1e-6)
    drive(seq, t, t + 0.2)
    assert seq.stage == 'reach LEG1' and seq.claw_cmd[0] == seq.p.claw_open and not np.any(seq.claw_cmd[1:])


def test_a_claw_that_shuts_on_nothing_is_retried_then_reported():
    seq = M.Mounting(M.MountParams(max_tries=2), geometry=G)
    seq.start(0.0, stand_positions())
    tripped = lambda t, s: [s.stage == 'reach LEG1' and s.sub == 'close' and t - s.t_sub > 0.05] + [False] * 3  # noqa: E731
    drive(seq, 0.0, 60.0, tripped=tripped)
    assert seq.state == 'failed'
    assert 'reach LEG1' in seq.report and 'claw shut on nothing after 2 tries' in seq.report
    assert not np.any(seq.claw_cmd)                    # every claw closed


def test_a_grip_lost_later_stops_the_sequence():
    seq = M.Mounting(geometry=G)
    seq.start(0.0, stand_positions())
    state = {'lost_at': None}

    def gripping(t, s):
        if s.stage == 'reach LEG1' and s.sub == 'close':
            return [True, False, False, False]
        if s.stage == 'pull' and state['lost_at'] is None:
            state['lost_at'] = t
        return [state['lost_at'] is None or t - state['lost_at'] < 0.3, False, False, False]
    drive(seq, 0.0, 60.0, gripping=gripping)
    assert seq.state == 'failed' and 'LEG1 lost its grip' in seq.report


def test_abort_holds_with_claws_closed():
    seq = M.Mounting(geometry=G)
    seq.start(0.0, stand_positions())
    t = drive(seq, 0.0, 5.0)
    assert seq.stage == 'reach LEG1' and seq.claw_cmd[0] > 0.0
    seq.abort(t, 'stopped by command')
    assert seq.state == 'failed' and 'stopped by command' in seq.report and not np.any(seq.claw_cmd)
    before = seq.references()
    assert np.allclose(seq.update(t + DT, before, [False] * 4, [False] * 4), before)


def test_straighten_plan_turns_the_body_parallel_to_the_gripped_feet():
    """Feet on a plane tilted 30 degrees nose-down under the body: the plan rotates the body by that angle,
    ends ``hug`` above the foot plane, and keeps every joint within its limits on the way."""
    seq = M.Mounting(geometry=G)
    tilt = math.radians(30.0)
    x = np.array([math.cos(tilt), 0.0, math.sin(tilt)])     # the plane rises towards the front
    n = np.array([-math.sin(tilt), 0.0, math.cos(tilt)])    # its normal, towards the body
    c = -0.12 * n
    feet = np.array([c + x * dx + np.array([0.0, dy, 0.0]) for dx, dy in
                     ((0.11, 0.22), (0.11, -0.22), (-0.11, 0.22), (-0.11, -0.22))])
    seq.measured = body_to_hip(feet, G)
    f, c2, n2, x2 = seq._surface_plane()
    assert n2 == pytest.approx(n, abs=1e-9) and x2 == pytest.approx(x, abs=1e-9)
    assert seq._plan_straighten(f, c2, n2, x2)
    assert np.linalg.norm(seq.target_rot) == pytest.approx(tilt, abs=1e-6)
    R, o = seq._path_pose(1.0)
    ends = (feet - o) @ R                                    # the feet in the final body frame
    assert ends[:, 2] == pytest.approx(np.full(4, -seq.p.hug), abs=1e-6)


def _joint_angles(ref):
    q = np.asarray(ref).reshape(4, 4)[:, :3]
    return q


def test_a_reaching_foot_is_never_driven_against_a_joint_stop():
    """The first front leg's reach goes on past FRONT_REACH (q1 0.75 rad) until blocked: nothing blocks it here,
    so it goes ``reach_depth`` further, and its hip would pass its 0.8 rad stop (where the stop, not the bark,
    would hold the foot back and the lag judgement would take it for the surface). Its references stay
    ``reach_margin`` inside every joint's limits all the way along the press."""
    seq = M.Mounting(geometry=G)
    seq.start(0.0, stand_positions())
    pos, t, worst = stand_positions(), 0.0, 0.0
    pressed = False
    while t < 12.0 and seq.state == 'running' and seq.stage in ('rear_up', 'reach LEG1'):
        ref = seq.update(t, pos, [False] * 4, [False] * 4)
        pressed |= seq.sub == 'press'
        if seq.stage == 'reach LEG1' and seq.sub == 'press':
            for j, (lo, hi) in enumerate(M.JOINT_LIMITS):
                worst = max(worst, float(ref[j]) - (hi - seq.p.reach_margin), (lo + seq.p.reach_margin) - float(ref[j]))
        pos = ref.copy()
        t += DT
    assert pressed and any(text == 'reach LEG1: close' for _t, text in seq.log)
    assert worst <= 1e-9
    # the unclamped path would have passed the stop: the clamp is what kept it inside
    d = M.feet_of([M.FRONT_REACH], G)[0] - M.feet_of([M.LIFT], G)[0]
    far = M.feet_of([M.FRONT_REACH], G)[0] + d / np.linalg.norm(d) * seq.p.reach_depth
    assert math.atan2(far[0], far[1]) > M.JOINT_LIMITS[0][1]
    assert seq._inside_limits(far) == pytest.approx(M.feet_of([[M.JOINT_LIMITS[0][1] - seq.p.reach_margin,
                                                                *M.inverse(*far, G)[1:]]], G)[0], abs=1e-9)


def test_rear_legs_reach_down_the_body_normal_with_the_canela_along_it():
    """Both front claws grip: the rear left leg hovers ``rear_hover`` above the depth of the front feet,
    ``rear_radius`` from its hip towards REAR_REACH, and goes straight down the body normal, its canela
    (q2 - q3 from the normal) within 0.1 rad of it; shut on nothing, its next try reaches as before (from the
    lift point towards REAR_REACH)."""
    seq = M.Mounting(geometry=G)
    seq.start(0.0, stand_positions())
    pos, t = stand_positions(), 0.0
    press = []
    swings = []

    def gripping(s):
        return [j in s.held or (s.stage == f'reach LEG{j + 1}' and s.sub == 'close') for j in (0, 1)] + [False, False]

    while t < 60.0 and seq.state == 'running':
        tripped = [False, False, seq.stage == 'reach LEG3' and seq.sub == 'close' and t - seq.t_sub > 0.05, False]
        ref = seq.update(t, pos, gripping(seq), tripped)
        if seq.stage == 'reach LEG3':
            if seq.sub == 'press':
                press.append((seq.tries, _joint_angles(ref)[2].copy(), seq.direction.copy()))
            if seq.sub == 'swing':
                swings.append((seq.tries, seq.move_to[2].copy()))
        pos = ref.copy()
        t += DT
    assert seq.state == 'failed' and 'reach LEG3' in seq.report and 'shut on nothing' in seq.report
    first = [q for n, q, _d in press if n == 0]
    assert first and all(d == pytest.approx([0.0, 0.0, -1.0]) for n, _q, d in press if n == 0)
    assert max(abs(q[1] - q[2]) for q in first) < 0.1
    hover = next(f for n, f in swings if n == 0)
    assert math.hypot(hover[0], hover[1]) == pytest.approx(seq.p.rear_radius, abs=1e-6)
    front_depth = min(seq.measured[0][2], seq.measured[1][2])
    assert hover[2] == pytest.approx(min(-0.03, front_depth + seq.p.rear_hover), abs=0.01)
    second = next(f for n, f in swings if n == 1)
    assert second == pytest.approx(np.array(M.REAR_REACH), abs=1e-6)


def test_the_second_front_leg_braces_for_the_first_ones_later_tries():
    """With the first front foot lifted, the nose rests on the second one alone: after a first try that shut
    on nothing, the second presses further down (BRACE) for the next tries; once the first claw grips and
    pulls the nose up, it goes back to the reared posture."""
    seq = M.Mounting(geometry=G)
    seq.start(0.0, stand_positions())
    t = drive(seq, 0.0, seq.p.rear_up_time + seq.p.settle_time + 0.01)
    assert seq.stage == 'reach LEG1'
    t = drive(seq, t, t + seq.p.swing_time)
    assert _joint_angles(seq.references())[1] == pytest.approx(M.REAR_UP_FRONT, abs=1e-6)   # first try: no brace
    ref = None
    while seq.tries == 0 and seq.state == 'running':
        shut = seq.sub == 'close' and t - seq.t_sub > 0.05
        ref = seq.update(t, seq.references(), [False] * 4, [shut, False, False, False])
        t += DT
    t = drive(seq, t, t + seq.p.swing_time)
    q = _joint_angles(seq.references())
    assert seq.stage == 'reach LEG1' and seq.tries == 1
    assert q[1] == pytest.approx(M.BRACE, abs=1e-6) and q[1][1] < M.REAR_UP_FRONT[1]
    assert q[2] == pytest.approx(M.REAR_UP_REAR, abs=1e-6)
    grip = lambda t, s: [s.stage != 'reach LEG1' or s.sub == 'close', False, False, False]  # noqa: E731
    while seq.stage != 'pull' or seq._moving(t):
        ref = seq.update(t, seq.references(), grip(t, seq), [False] * 4)
        t += DT
    assert _joint_angles(ref)[1] == pytest.approx(M.REAR_UP_FRONT, abs=1e-6)
