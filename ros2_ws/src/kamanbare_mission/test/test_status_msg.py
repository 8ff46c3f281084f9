"""status_msg: Mission Control's status dict -> MissionStatus -> the protocol's telemetry object."""

import math

from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message

from kamanbare_interfaces.msg import ClawState, MissionStatus
from kamanbare_mission import status_msg

STATUS = {
    'state': 'fault', 'reason': 'fall detected: free fall', 'target_height_m': None, 'height_m': None,
    'height_valid': False, 'height_invalid_reason': 'fall detected', 'height_last_valid_m': 0.42,
    'fall': {'t': 12.5, 'cause': 'free fall', 'reason': 'fall detected: free fall', 'mean_g': 0.1},
    'velocity_mps': 0.0, 'gait': 'walk', 'speed_mps': 0.02,
    'battery': {'status': 'low', 'voltage': 11.05, 'fraction': None},
    'faults': {'fall': 'fall detected: free fall'}, 'silent': ['actuators_control'],
    'last_report': {'t': 11.0, 'level': 'ERROR', 'message': 'obstacle'},
    'heard_age_s': {'general_control': 0.25, 'actuators_control': None},
    'history': [{'t': 1.0, 'from': 'idle', 'to': 'climbing', 'reason': 'climb_to 1 m'},
                {'t': 12.5, 'from': 'climbing', 'to': 'fault', 'reason': 'fall detected: free fall'}],
    'on_surface': True, 'stamp': 12.75,
    'joints': {'j11': 0.1, 'j12': -0.2, 'j13': 0.3, 'claw1': 0.9},
    'odometry': {'height_m': 0.42, 'distance_m': 0.5, 'strides': [3, 3, 2, 3], 'method': 'gait odometry'},
    'inspections': 4, 'fall_detection': {'enabled': True, 'fallen': True, 'mean_g': 0.1},
}


def test_status_survives_the_typed_topic():
    claws = [ClawState(name='claw1', grip=ClawState.UNKNOWN, angle=0.9, closed=False)]
    msg = status_msg.to_msg(STATUS, claws, Time(sec=12, nanosec=750_000_000))
    msg = deserialize_message(serialize_message(msg), MissionStatus)
    assert msg.state == MissionStatus.FAULT and math.isnan(msg.height) and math.isnan(msg.battery_fraction)
    d = status_msg.to_dict(msg)
    for key in ('state', 'reason', 'target_height_m', 'height_m', 'height_valid', 'height_invalid_reason',
                'height_last_valid_m', 'velocity_mps', 'gait', 'speed_mps', 'faults', 'silent', 'last_report',
                'heard_age_s', 'history', 'on_surface', 'stamp', 'joints', 'odometry', 'inspections'):
        assert d[key] == STATUS[key], key
    assert d['battery'] == {'status': 'low', 'voltage': 11.05, 'fraction': None}
    assert d['fall'] == {'t': 12.5, 'cause': 'free fall', 'reason': 'fall detected: free fall'}
    assert d['fall_detection'] == {'enabled': True, 'fallen': True}
    assert d['legs']['LEG1'] == {'hip': 0.1, 'elevation': -0.2, 'knee': 0.3, 'claw': 0.9, 'gripping': False}
    assert d['legs']['LEG2'] == {'hip': None, 'elevation': None, 'knee': None, 'claw': None, 'gripping': None}


def test_an_empty_status_gives_defaults_not_errors():
    d = status_msg.to_dict(status_msg.to_msg({'state': 'idle'}, [], Time()))
    assert d['state'] == 'idle' and d['fall'] is None and d['last_report'] is None and d['height_m'] is None
    assert d['battery']['status'] == MissionStatus.BATTERY_UNKNOWN and d['history'] == []
