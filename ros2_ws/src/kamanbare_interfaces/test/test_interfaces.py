"""The generated Python types of kamanbare_interfaces: they import, keep their constants, and survive
a round trip through rclpy's CDR serialization (what the middleware and rosbag2 carry)."""

from __future__ import annotations

import math

import pytest

rclpy_serialization = pytest.importorskip('rclpy.serialization')

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import KeyValue  # noqa: E402

from kamanbare_interfaces.action import ClimbTo, Descend, Dismount, Inspect, Mount  # noqa: E402
from kamanbare_interfaces.msg import (  # noqa: E402
    ClawState,
    ClawStates,
    CpgState,
    InspectionSample,
    MissionStatus,
    MissionTransition,
    SensorFrame,
    SwitchStates,
)
from kamanbare_interfaces.srv import MissionCommand, SetGait, TakeSample  # noqa: E402

CHANNELS = [f'{j}' for leg in (1, 2, 3, 4) for j in (f'j{leg}1', f'j{leg}2', f'j{leg}3', f'claw{leg}')]


def round_trip(msg):
    data = rclpy_serialization.serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 4
    back = rclpy_serialization.deserialize_message(data, type(msg))
    assert back == msg, f'{type(msg).__name__} changed in a round trip:\n{msg}\n{back}'
    return back


def claws():
    return [ClawState(name=f'claw{k}', grip=g, angle=a, closed=a < 0.7)
            for k, g, a in ((1, ClawState.GRIPPING, 0.1), (2, ClawState.FREE, 1.2), (3, ClawState.SLIPPED, 0.3),
                            (4, ClawState.UNKNOWN, 0.65))]


def test_constants():
    assert (ClawState.FREE, ClawState.GRIPPING, ClawState.SLIPPED) == (0, 1, 2)
    assert (SwitchStates.LOWER, SwitchStates.OPEN, SwitchStates.UPPER) == (-1, 0, 1)
    assert MissionStatus.CLIMBING == 'climbing' and MissionStatus.FAULT == 'fault'
    assert MissionCommand.Request.STOP == 'stop'
    assert Descend.Goal().height == 0.0 and SetGait.Request().speed == 0.0


def test_sensor_frame_round_trip():
    f = SensorFrame(tick=12345, control_period=0.005, name=CHANNELS,
                    position=[0.01 * i for i in range(16)], velocity=[-0.5 * i for i in range(16)],
                    effort=[0.25] * 16, switches=[-1, 0, 1, 0] * 4, claws=claws())
    f.header.stamp = Time(sec=61, nanosec=725_000_000)
    f.header.frame_id = 'base_link'
    f.imu.header.frame_id = 'imu_link'
    f.imu.linear_acceleration.z = 9.81
    f.imu.orientation.w = 1.0
    f.battery.voltage = 12.125           # float32 fields: values exact in float32
    f.battery.percentage = 0.9375
    f.battery.current = math.nan          # NaN is a valid 'not measured' (compared below by hand)
    back = rclpy_serialization.deserialize_message(rclpy_serialization.serialize_message(f), SensorFrame)
    assert math.isnan(back.battery.current)
    back.battery.current = f.battery.current = 0.0
    assert back == f
    assert list(back.switches) == [-1, 0, 1, 0] * 4 and back.tick == 12345
    assert [c.grip for c in back.claws] == [1, 0, 2, 255]


def test_messages_round_trip():
    round_trip(ClawStates(claws=claws()))
    round_trip(SwitchStates(name=CHANNELS, state=[0] * 16))
    round_trip(CpgState(gait='walk', running=True, leg=['LEG1', 'LEG2', 'LEG3', 'LEG4'],
                        output=[0.1, -0.2, 0.3, -0.4], output_rate=[1.0, 2.0, 3.0, 4.0],
                        u=[0.5] * 8, v=[0.25] * 8))
    round_trip(MissionStatus(state=MissionStatus.HOLDING, reason='reached 0.3 m', target_height=0.3, height=0.29,
                             height_valid=True, gait='walk', speed=0.02, on_surface=True,
                             battery_status=MissionStatus.BATTERY_OK, battery_voltage=12.0, battery_fraction=0.875,
                             faults=[KeyValue(key='battery', value='battery critical: 10.1 V')],
                             silent=['general_control'], claws=claws(), inspections=3,
                             history=[MissionTransition(t=1.5, from_state='idle', to_state='climbing',
                                                        reason='climb_to 0.3 m')],
                             monitored=['general_control'], heard_age=[0.25], joint_names=['j11'],
                             joint_positions=[0.1], odometry_strides=[1, 2, 3, 4]))
    round_trip(InspectionSample(seq=4, trigger='height', height=0.2, height_valid=True,
                                height_method='gait odometry (mission_control)', temperature=21.5,
                                relative_humidity=0.61, illuminance=12000.0, valid=True, mission_state='holding'))


def test_services_and_actions_round_trip():
    round_trip(SetGait.Request(gait='trot', speed=0.03))
    round_trip(SetGait.Response(success=False, message='gait changes need the robot standing', gait='walk',
                                speed=0.02))
    round_trip(MissionCommand.Request(command=MissionCommand.Request.RESET, set_height=True, height=0.0))
    round_trip(MissionCommand.Response(accepted=True, state='idle', message='fault cleared'))
    round_trip(TakeSample.Request())
    round_trip(TakeSample.Response(success=True, message='sample 3 taken',
                                   sample=InspectionSample(seq=3, trigger='request', temperature=20.5)))
    for action in (ClimbTo, Descend):
        round_trip(action.Goal(height=0.5))
        round_trip(action.Result(success=True, message='reached 0.5 m', state='holding', height=0.49, elapsed=20.0))
        round_trip(action.Feedback(state='climbing', height=0.2, target_height=0.5, remaining=0.3, claws=claws(),
                                   elapsed=8.0))
    round_trip(Inspect.Result(success=True, state='holding', sample=InspectionSample(seq=1, temperature=20.0)))
    round_trip(Inspect.Feedback(state='inspecting', height=0.1, claws=claws()))
    for action in (Mount, Dismount):
        round_trip(action.Result(success=False, message='general_control: mount failed: no bark', state='fault',
                                 on_surface=False))
        round_trip(action.Feedback(state='mounting', stage='reach', height=0.0, claws=claws(), elapsed=1.5))
    # the action's wrapped types (what an action server actually sends) too
    goal = ClimbTo.Impl.SendGoalService.Request(goal=ClimbTo.Goal(height=1.2))
    goal.goal_id.uuid = list(range(16))
    assert round_trip(goal).goal.height == 1.2
    fb = ClimbTo.Impl.FeedbackMessage(feedback=ClimbTo.Feedback(height=0.4))
    assert round_trip(fb).feedback.height == 0.4


def test_field_types_checked():
    """With ROS_PYTHON_CHECK_FIELDS (set by the test session) a wrong type is refused at once."""
    import os
    if os.environ.get('ROS_PYTHON_CHECK_FIELDS') != '1':
        pytest.skip('ROS_PYTHON_CHECK_FIELDS is not 1')
    with pytest.raises(AssertionError):
        ClawState(grip=300)
    with pytest.raises((AssertionError, TypeError)):
        SensorFrame(switches=[2.5])
    with pytest.raises(AssertionError):
        MissionStatus(state=3)
