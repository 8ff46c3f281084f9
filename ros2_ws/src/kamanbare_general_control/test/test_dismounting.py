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
