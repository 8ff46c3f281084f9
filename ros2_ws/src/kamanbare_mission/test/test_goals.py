"""Mission goals (the actions' logic) on top of the state machine, without ROS."""

import math

import pytest

from kamanbare_mission.goals import ABORTED, CANCELED, SUCCEEDED, GoalTracker
from kamanbare_mission.state_machine import HOLDING, IDLE, MissionConfig, MissionStateMachine


def setup(**kw):
    m = MissionStateMachine(MissionConfig(startup_grace_s=100.0, **kw))
    m.tick(0.0, 0.0)
    return m, GoalTracker(m)


def start(m, tr, command, args, now):
    return tr.begin(command, args, m.command(command, args, now), now)


def test_climb_succeeds_when_the_target_is_reached():
    m, tr = setup()
    g = start(m, tr, 'climb_to', {'height': 0.5}, 0.1)
    assert g.active and g.outcome.ok
    m.tick(1.0, 0.2)
    assert tr.update(1.0) == [] and g.active
    fb = tr.feedback(g, 1.0)
    assert fb['state'] == 'climbing' and fb['remaining'] == pytest.approx(0.3) and fb['elapsed'] == pytest.approx(0.9)
    m.tick(2.0, 0.49)
    assert tr.update(2.0) == [g]
    assert g.end.status == SUCCEEDED and g.end.state == HOLDING and 'reached 0.5 m' in g.end.message
    assert g.end.height == pytest.approx(0.49)


def test_refusal_ends_the_goal_with_its_reason():
    m, tr = setup()
    g = start(m, tr, 'descend', {'height': 0.0}, 0.1)       # on the ground already
    assert not g.active and g.end.status == ABORTED and 'not below the estimated height' in g.end.message
    assert tr.update(0.2) == [g] and tr.goal is None


def test_a_hold_or_fault_aborts_with_the_state_and_reason():
    m, tr = setup()
    g = start(m, tr, 'climb_to', {'height': 1.0}, 0.1)
    m.on_report(1, 'support point not found', 0.5)          # General Control WARN while moving: hold
    tr.update(0.5)
    assert g.end.status == ABORTED and g.end.message == 'holding: general_control: support point not found'
    g2 = start(m, tr, 'climb_to', {'height': 1.0}, 0.6)
    m.on_battery(9.0, math.nan, 0.7)                        # critical: fault
    tr.update(0.7)
    assert g2.end.status == ABORTED and g2.end.state == 'fault' and 'battery critical' in g2.end.message


def test_cancel_holds_a_climb_and_reports_canceled():
    m, tr = setup()
    g = start(m, tr, 'climb_to', {'height': 1.0}, 0.1)
    cmd = tr.cancel(g)
    assert cmd == 'hold'
    assert m.command(cmd, {}, 0.2).ok
    tr.update(0.2)
    assert g.end.status == CANCELED and m.state == HOLDING
    assert tr.cancel(g) is None                              # over: nothing to cancel


def test_a_newer_goal_supersedes_the_active_one():
    m, tr = setup()
    g1 = start(m, tr, 'climb_to', {'height': 1.0}, 0.1)
    g2 = start(m, tr, 'climb_to', {'height': 2.0}, 0.2)
    assert g1.end.status == ABORTED and 'superseded by climb_to height=2' in g1.end.message and g2.active
    # a target changed behind the tracker's back (another command path) ends the goal too
    m.command('climb_to', {'height': 3.0}, 0.3)
    tr.update(0.3)
    assert g2.end.status == ABORTED and 'target changed' in g2.end.message


def test_inspection_success_and_failure():
    m, tr = setup()
    g = start(m, tr, 'inspect', {}, 0.1)
    assert m.inspection_requested
    m.inspection_done(True, 'sample taken', 0.5)
    tr.update(0.5)
    assert g.end.status == SUCCEEDED and g.end.state == IDLE
    g = start(m, tr, 'inspect', {}, 1.0)
    m.tick(10.0, 0.0)                                       # no sample within inspection_timeout_s
    tr.update(10.0)
    assert g.end.status == ABORTED and 'inspection failed' in g.end.message


def test_mount_sequence_end_and_failure():
    m, tr = setup(start_on_ground=True)
    g = start(m, tr, 'climb_to', {'height': 1.0}, 0.1)
    assert g.end.status == ABORTED and 'mount first' in g.end.message
    g = start(m, tr, 'mount', {}, 0.2)
    assert g.active and m.transition_requested == 'mount'
    m.on_transition('mount', True, 'four claws grip', 3.0)
    tr.update(3.0)
    assert g.end.status == SUCCEEDED and m.on_surface
    g = start(m, tr, 'dismount', {}, 4.0)
    m.on_transition('dismount', False, 'no ground found', 5.0)
    tr.update(5.0)
    assert g.end.status == ABORTED and 'dismount failed: no ground found' in g.end.message


def test_stop_cancels_a_mount_sequence():
    m, tr = setup(start_on_ground=True)
    g = start(m, tr, 'mount', {}, 0.2)
    assert tr.cancel(g) == 'stop'
    m.command('stop', {}, 0.3)
    assert m.transition_stop
    tr.update(0.3)
    assert g.end.status == CANCELED and m.state == IDLE


def test_only_goal_commands():
    m, tr = setup()
    with pytest.raises(ValueError):
        tr.begin('stop', {}, m.command('stop', {}, 0.1), 0.1)
