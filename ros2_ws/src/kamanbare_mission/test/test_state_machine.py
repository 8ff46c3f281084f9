"""Mission Control's state machine, without ROS."""

import json
import math

import pytest

from kamanbare_mission.state_machine import (
    CLIMBING,
    DESCENDING,
    FAULT,
    HOLDING,
    IDLE,
    INSPECTING,
    MissionConfig,
    MissionStateMachine,
)


def machine(**kw):
    cfg = MissionConfig(startup_grace_s=kw.pop('grace', 5.0), silence_timeout_s=1.0, **kw)
    m = MissionStateMachine(cfg)
    m.tick(0.0, 0.0)
    return m


def alive(m, t):
    for s in m.config.monitored:
        m.heard(s, t)


def test_climb_reach_hold_inspect_descend():
    m = machine()
    assert m.command('climb_to', {'height': 1.0}, 0.1).ok
    assert m.state == CLIMBING and m.velocity() == pytest.approx(m.config.speed_mps)
    alive(m, 0.5)
    m.tick(0.5, 0.5)
    assert m.state == CLIMBING
    m.tick(0.6, 0.99)                              # within tolerance
    assert m.state == HOLDING and m.velocity() == 0.0 and 'reached' in m.reason
    out = m.command('inspect', {}, 0.7)
    assert out.ok and m.state == INSPECTING and m.inspection_requested
    m.inspection_done(True, 'sample 1', 0.8)
    assert m.state == HOLDING
    assert m.command('descend', {'height': 0.0}, 0.9).ok and m.velocity() < 0
    alive(m, 1.0)
    m.tick(1.0, 0.01)
    assert m.state == IDLE and m.reason == 'on the ground'


@pytest.mark.parametrize('state_setup, command, args, fragment', [
    ('idle', 'hold', {}, 'idle'),
    ('idle', 'descend', {'height': 0.0}, 'not below'),
    ('idle', 'climb_to', {'height': 31.0}, 'max_height'),
    ('idle', 'reset', {}, 'not in fault'),
    ('climbing', 'inspect', {}, 'hold first'),
    ('climbing', 'climb_to', {'height': 0.01}, 'not above'),
    ('holding', 'hold', {}, 'already'),
    ('inspecting', 'climb_to', {'height': 2.0}, 'inspection in progress'),
    ('inspecting', 'inspect', {}, 'already'),
    ('fault', 'climb_to', {'height': 2.0}, 'reset first'),
    ('fault', 'inspect', {}, 'reset first'),
])
def test_commands_that_do_not_fit_are_refused_with_reason(state_setup, command, args, fragment):
    m = machine()
    if state_setup in ('climbing', 'holding'):
        m.command('climb_to', {'height': 1.0}, 0.0)
    if state_setup == 'holding':
        m.command('hold', {}, 0.0)
    if state_setup == 'inspecting':
        m.command('inspect', {}, 0.0)
    if state_setup == 'fault':
        m.on_report(2, 'support point not found', 0.0)
    assert m.state == state_setup
    before = m.state
    out = m.command(command, args, 0.1)
    assert not out.ok and fragment in out.message
    assert m.state == before


def test_stop_accepted_everywhere_and_zero_velocity():
    m = machine()
    m.command('climb_to', {'height': 1.0}, 0.0)
    assert m.command('stop', {}, 0.1).ok and m.state == IDLE and m.velocity() == 0.0
    m.on_report(2, 'boom', 0.2)
    out = m.command('stop', {}, 0.3)
    assert out.ok and m.state == FAULT and m.velocity() == 0.0


def test_general_control_reports_warn_holds_error_faults():
    m = machine()
    m.command('climb_to', {'height': 2.0}, 0.0)
    m.on_report(1, 'leg 2: support point not found, retrying', 0.1)
    assert m.state == HOLDING and 'support point' in m.reason
    m.command('climb_to', {'height': 2.0}, 0.2)
    m.on_report(0, 'ok', 0.3)
    assert m.state == CLIMBING
    m.on_report(2, 'obstacle: leg 1 blocked', 0.4)
    assert m.state == FAULT and m.velocity() == 0.0 and 'obstacle' in m.reason
    assert m.command('reset', {}, 0.5).ok and m.state == IDLE


def test_silence_faults_and_reset_needs_cause_gone():
    m = machine(grace=2.0)
    alive(m, 0.0)
    m.tick(0.9)
    assert m.state == IDLE
    m.heard('general_control', 1.5)
    m.tick(1.6)                      # actuators_control last heard at 0.0
    assert m.state == FAULT and 'actuators_control silent' in m.reason
    out = m.command('reset', {}, 1.7)
    assert not out.ok and 'persists' in out.message
    alive(m, 1.8)
    assert m.command('reset', {}, 1.9).ok and m.state == IDLE


def test_never_heard_faults_after_startup_grace():
    m = machine(grace=3.0)
    m.tick(2.9)
    assert m.state == IDLE
    m.tick(3.1)
    assert m.state == FAULT and 'never heard' in m.reason


@pytest.mark.parametrize('action, expected', [('descend', DESCENDING), ('hold', HOLDING)])
def test_low_battery_action(action, expected):
    m = machine(low_battery_action=action)
    m.command('climb_to', {'height': 3.0}, 0.0)
    m.tick(0.1, 1.0)
    m.on_battery(12.0, math.nan, 0.2)
    assert m.state == CLIMBING and m.battery == 'ok'
    m.on_battery(10.5, math.nan, 0.3)
    assert m.state == expected and 'battery low' in m.reason and m.battery == 'low'
    out = m.command('climb_to', {'height': 3.0}, 0.4)
    assert not out.ok and 'battery' in out.message
    m.on_battery(10.9, math.nan, 0.5)          # inside the hysteresis band: still low
    assert m.battery == 'low'
    m.on_battery(9.0, math.nan, 0.6)
    assert m.state == FAULT and m.battery == 'critical'


def test_battery_fraction_alone_counts():
    m = machine()
    m.on_battery(math.nan, 0.05, 0.1)
    assert m.state == FAULT and m.battery == 'critical'


def test_inspection_timeout_returns():
    m = machine()
    m.command('inspect', {}, 0.0)
    alive(m, m.config.inspection_timeout_s)
    m.tick(m.config.inspection_timeout_s + 0.1)
    assert m.state == IDLE and 'inspection failed' in m.reason


def test_set_gait():
    m = machine()
    assert m.command('set_gait', {'gait': 'walk', 'speed': 0.05}, 0.0).ok and m.speed == 0.05
    assert not m.command('set_gait', {'gait': 'gallop'}, 0.0).ok
    assert not m.command('set_gait', {'gait': 'walk', 'speed': 5.0}, 0.0).ok
    m.command('climb_to', {'height': 1.0}, 0.0)
    assert m.velocity() == 0.05
    out = m.command('set_gait', {'gait': 'trot'}, 0.1)
    assert not out.ok and 'standing' in out.message and m.gait == 'walk'
    assert m.command('set_gait', {'gait': 'walk', 'speed': 0.03}, 0.1).ok and m.velocity() == 0.03
    m.command('hold', {}, 0.2)
    assert m.command('set_gait', {'gait': 'trot'}, 0.3).ok and m.gait == 'trot'


def test_snapshot_has_the_status_fields():
    m = machine()
    s = m.snapshot()
    for key in ('state', 'reason', 'height_m', 'battery', 'faults', 'gait', 'history', 'heard_age_s'):
        assert key in s


def test_gait_applied_is_the_truth_whatever_the_state():
    m = machine()
    m.command('climb_to', {'height': 1.0}, 0.0)
    m.gait_applied('trot', 0.04)
    assert m.gait == 'trot' and m.velocity() == 0.04


def test_a_fall_faults_stops_motion_and_invalidates_the_height_until_a_reset_gives_it():
    m = machine()
    alive(m, 0.0)
    assert m.command('climb_to', {'height': 1.0}, 0.1).ok
    m.tick(0.5, 0.29)
    assert m.snapshot()['height_valid'] is True and m.snapshot()['height_m'] == 0.29
    m.on_fall('fall detected: free fall 0.12 s; claws: 0 holding', 0.6, {'cause': 'free fall'})
    assert m.state == FAULT and m.velocity() == 0.0 and m.reason.startswith('fall detected: free fall')
    s = m.snapshot()
    assert s['height_valid'] is False and s['height_m'] is None and s['height_last_valid_m'] == 0.29
    assert 'free fall' in s['height_invalid_reason'] and s['fall']['cause'] == 'free fall'
    assert 'fall' in s['faults']
    alive(m, 0.7)
    m.tick(0.7, 0.35)                  # the odometry keeps counting steps: not taken as the height
    assert m.snapshot()['height_m'] is None and m.height == 0.29
    for name, args in (('climb_to', {'height': 2.0}), ('descend', {}), ('inspect', {})):
        assert not m.command(name, args, 0.8).ok and m.state == FAULT
    out = m.command('reset', {}, 0.9)
    assert not out.ok and 'height estimate is invalid' in out.message and '"height": 0' in out.message
    assert m.command('stop', {}, 0.95).ok and m.state == FAULT
    out = m.command('reset', {'height': 0.0}, 1.0)
    assert out.ok and m.state == IDLE and m.height_restart == 0.0
    s = m.snapshot()
    assert s['height_valid'] is True and s['height_m'] == 0.0 and s['fall'] is None and not s['faults']


def test_reset_with_a_height_restarts_the_estimate_after_any_fault():
    m = machine()
    m.on_report(2, 'gave up', 0.2)
    assert m.command('reset', {'height': 0.5}, 0.3).ok and m.height == 0.5 and m.height_restart == 0.5



def test_descend_from_fault_only_when_safe():
    m = machine()
    alive(m, 0.0)
    m.command('climb_to', {'height': 1.0}, 0.1)
    m.tick(0.2, 0.5)
    m.on_report(2, 'support: LEG2 support point not found', 0.3)
    assert m.state == FAULT
    out = m.command('descend', {}, 0.4)
    assert out.ok and m.state == 'descending' and not m.faults and 'from fault' in m.reason
    m.on_fall('fall detected: free fall', 0.5)
    out = m.command('descend', {}, 0.6)
    assert not out.ok and 'height estimate invalid' in out.message and m.state == FAULT


def test_descend_refused_in_fault_while_a_source_is_silent():
    m = machine()
    alive(m, 0.0)
    m.tick(0.1, 0.4)
    m.heard('actuators_control', 1.5)
    m.tick(1.5, 0.4)
    assert m.state == FAULT
    out = m.command('descend', {}, 1.6)
    assert not out.ok and 'general_control silent' in out.message


def test_checkpoint_restore_round_trip():
    m = machine()
    alive(m, 0.0)
    m.command('climb_to', {'height': 1.0}, 0.1)
    alive(m, 0.2)
    m.tick(0.2, 0.3)
    r = machine()
    what = r.restore(json.loads(json.dumps(m.checkpoint())), 50.0)
    assert r.state == 'climbing' and r.target_height == 1.0 and r.height == 0.3 and 'climbing' in what
    assert 'resumed' in r.reason and r.velocity() > 0
    r.tick(50.5, 0.31)                 # timed from the restart: the gap before it is no silence
    assert r.state == 'climbing'
    m.on_report(2, 'support: LEG1 support point not found', 0.3)
    r = machine()
    r.restore(m.checkpoint(), 60.0)
    assert r.state == FAULT and 'general_control' in r.faults
    for bad in ({'state': 'flying', 'height': 0.0}, {'state': 'idle', 'height': float('nan')},
                {'state': 'idle', 'height': 0.0, 'speed': 1e308}):
        with pytest.raises(ValueError):
            machine().restore(bad, 0.0)
