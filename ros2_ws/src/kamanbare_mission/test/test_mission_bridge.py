"""Communication's translation of goal answers into protocol replies and pushes, without ROS."""

import math

from kamanbare_interfaces.action import ClimbTo, Mount
from kamanbare_interfaces.msg import ClawState
from kamanbare_mission import protocol
from kamanbare_mission.mission_actions import sample_message
from kamanbare_mission.mission_bridge import control_reply, feedback_push, goal_reply, result_push, sample_dict


def test_first_feedback_accepts_and_a_refusal_keeps_its_reason():
    fb = ClimbTo.Feedback(state='climbing', message='climbing to 0.3 m from 0.050 m', height=0.05,
                          target_height=0.3, remaining=0.25)
    assert goal_reply(7, 'climb_to', feedback=fb) == {
        'id': 7, 'result': {'accepted': True, 'state': 'climbing', 'message': 'climbing to 0.3 m from 0.050 m',
                            'goal': '7'}}
    refused = ClimbTo.Result(success=False, state='idle', height=0.0,
                             message='refused: on the ground: mount first')
    assert goal_reply('a', 'climb_to', result=refused, status=6) == {
        'id': 'a', 'error': {'code': protocol.REFUSED, 'message': 'on the ground: mount first'}}
    done = Mount.Result(success=True, state='idle', message='mounted: four claws grip', on_surface=True)
    rep = goal_reply('b', 'mount', result=done, status=4)
    assert rep['result'] == {'accepted': True, 'state': 'idle', 'message': 'mounted: four claws grip',
                             'goal': 'b', 'status': 'succeeded'}


def test_pushes_are_json_safe():
    fb = ClimbTo.Feedback(state='climbing', height=math.nan, target_height=0.3, remaining=math.nan,
                          claws=[ClawState(name='claw1', angle=0.2, closed=True)], elapsed=1.5)
    push = feedback_push('g1', 'climb_to', fb)
    assert push['height_m'] is None and push['remaining_m'] is None and push['claws']['claw1']['closed'] is True
    assert protocol.encode_push('goals', push).endswith(b'\n')
    res = ClimbTo.Result(success=False, state='holding', height=0.21, message='holding: general_control: obstacle')
    assert result_push('g1', 'climb_to', 6, res) == {
        'goal': 'g1', 'command': 'climb_to', 'event': 'result', 'status': 'aborted', 'success': False,
        'message': 'holding: general_control: obstacle', 'state': 'holding', 'height_m': 0.21}


def test_control_replies():
    assert control_reply(1, True, 'idle', 'standing still')['result']['state'] == 'idle'
    assert control_reply(2, False, 'idle', 'no mission to hold: idle')['error'] == {
        'code': 'refused', 'message': 'no mission to hold: idle'}


def test_inspection_samples_round_trip_through_the_typed_message():
    from rclpy.serialization import deserialize_message, serialize_message

    from kamanbare_interfaces.msg import InspectionSample
    record = {'seq': 3, 'stamp': 12.25, 'trigger': 'request', 'height_m': 0.3, 'height_method': 'gait odometry',
              'height_valid': True, 'temperature_c': 21.5, 'relative_humidity': None, 'illuminance_lux': 900.0,
              'faults': {'humidity': 'stuck for 5 s'}, 'valid': False, 'mission_state': 'inspecting'}
    msg = deserialize_message(serialize_message(sample_message(record)), InspectionSample)
    assert math.isnan(msg.relative_humidity)
    assert sample_dict(msg) == record
    invalid = sample_dict(sample_message(dict(record, height_m=None, height_valid=False)))
    assert invalid['height_m'] is None and invalid['height_valid'] is False
