"""Mission Control's mount and dismount commands (state machine, without ROS)."""

import pytest

from kamanbare_mission import protocol
from kamanbare_mission.state_machine import (
    CLIMBING,
    DISMOUNTING,
    FAULT,
    HOLDING,
    IDLE,
    MOUNTING,
    MissionConfig,
    MissionStateMachine,
)


def machine(on_ground: bool):
    m = MissionStateMachine(MissionConfig(startup_grace_s=5.0, start_on_ground=on_ground))
    m.tick(0.0, 0.0)
    return m


def test_mount_and_dismount_are_mission_commands():
    assert {'mount', 'dismount'} <= set(protocol.MISSION_COMMANDS)
    assert protocol.parse_request('{"id": 1, "command": "mount"}', allowed=protocol.MISSION_COMMANDS).command == 'mount'
    with pytest.raises(protocol.ProtocolError, match='unknown argument'):
        protocol.parse_request('{"id": 2, "command": "mount", "args": {"height": 1}}',
                               allowed=protocol.MISSION_COMMANDS)


def test_mount_from_the_ground_then_climb():
    m = machine(on_ground=True)
    assert not m.on_surface
    out = m.command('climb_to', {'height': 0.5}, 0.1)
    assert not out.ok and 'mount first' in out.message
    out = m.command('mount', {}, 0.2)
    assert out.ok and m.state == MOUNTING and m.transition_requested == 'mount' and m.velocity() == 0.0
    for cmd, args in (('climb_to', {'height': 0.5}), ('descend', {}), ('mount', {}), ('dismount', {})):
        assert not m.command(cmd, args, 0.3).ok, cmd           # nothing else while mounting
    m.on_transition('mount', True, 'mounted: four claws gripping', 5.0)
    assert m.state == IDLE and m.on_surface and m.height_restart == 0.0
    out = m.command('mount', {}, 5.1)
    assert not out.ok and 'already on the surface' in out.message
    assert m.command('climb_to', {'height': 0.5}, 5.2).ok and m.state == CLIMBING


def test_mount_refused_on_the_surface_and_failure_is_a_fault():
    m = machine(on_ground=False)
    out = m.command('mount', {}, 0.1)
    assert not out.ok and 'already on the surface' in out.message and m.state == IDLE
    g = machine(on_ground=True)
    assert g.command('mount', {}, 0.1).ok
    g.on_transition('mount', False, 'mount stopped at reach LEG1: claw shut on nothing', 3.0)
    assert g.state == FAULT and 'reach LEG1' in g.reason and not g.on_surface


def test_stop_while_mounting_stops_the_sequence():
    m = machine(on_ground=True)
    assert m.command('mount', {}, 0.1).ok
    assert m.command('stop', {}, 0.5).ok
    assert m.state == IDLE and m.transition_stop
    m.on_transition('mount', False, 'stopped by command', 0.6)   # the sequence's report arrives late: no fault
    assert m.state == IDLE


def test_dismount_only_at_the_bottom_of_the_surface():
    g = machine(on_ground=True)
    out = g.command('dismount', {}, 0.1)
    assert not out.ok and 'already on the ground' in out.message
    m = machine(on_ground=False)
    m.tick(0.2, 0.4)                                   # 0.4 m up
    out = m.command('dismount', {}, 0.3)
    assert not out.ok and 'descend to the ground first' in out.message
    assert m.command('climb_to', {'height': 0.6}, 0.4).ok
    assert not m.command('dismount', {}, 0.5).ok      # moving
    m.tick(0.6, 0.6)
    assert m.state == HOLDING
    assert m.command('descend', {}, 0.7).ok
    m.tick(1.0, 0.01)
    assert m.state == IDLE
    out = m.command('dismount', {}, 1.1)
    assert out.ok and m.state == DISMOUNTING and m.transition_requested == 'dismount'
    m.on_transition('dismount', True, 'standing on the ground', 9.0)
    assert m.state == IDLE and not m.on_surface
    assert not m.command('descend', {}, 9.1).ok


def test_low_battery_while_mounting_lets_the_mount_finish():
    m = machine(on_ground=True)
    m.on_battery(12.0, 0.9, 0.05)
    assert m.command('mount', {}, 0.1).ok
    m.tick(0.5, 0.03)                                  # the gait odometry moves while the legs do
    m.on_battery(10.6, 0.9, 1.0)                       # sags under the mount's load
    assert m.state == MOUNTING and m.battery == 'low'
    m.on_transition('mount', True, 'mounted', 2.0)
    assert m.state == IDLE and m.on_surface
    out = m.command('climb_to', {'height': 0.5}, 2.1)
    assert not out.ok and 'battery low' in out.message
