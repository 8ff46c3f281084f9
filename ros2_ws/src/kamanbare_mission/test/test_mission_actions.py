"""mission_control's actions and typed services, on a real process; the test process plays the robot
(robot_stub.FakeRobot) and is the action client. Silence is not tested here: a long silence_timeout_s
keeps a loaded machine's late heartbeats from faulting the mission in the middle of a goal."""

import importlib.util
import math
import pathlib
import time

from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.action import ActionClient

from kamanbare_interfaces.action import ClimbTo, Descend, Inspect, Mount
from kamanbare_interfaces.srv import MissionCommand, SetGait, TakeSample
from kamanbare_testing import executable

_spec = importlib.util.spec_from_file_location('robot_stub', pathlib.Path(__file__).with_name('robot_stub.py'))
stub = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(stub)

PARAMS = ['--ros-args', '-p', 'speed_mps:=0.1', '-p', 'startup_grace_s:=10.0', '-p', 'silence_timeout_s:=5.0',
          '-p', 'status_rate_hz:=5.0', '-p', 'feedback_rate_hz:=10.0']


class Goal:
    """One goal sent with an ActionClient: its acceptance, feedback and result as they arrive."""

    def __init__(self, ros, client, goal):
        self.ros, self.feedback, self.handle, self.result = ros, [], None, None
        future = client.send_goal_async(goal, feedback_callback=lambda m: self.feedback.append(m.feedback))
        self.handle = ros.spin_until(lambda: future.done() and future.result(), 10, 'goal response')

    def wait(self, timeout=20.0):
        future = self.handle.get_result_async()
        self.result = self.ros.spin_until(lambda: future.done() and future.result(), timeout, 'goal result')
        return self.result.status, self.result.result


def start(launch, ros):
    proc = launch(executable('kamanbare_mission', 'mission_control') + PARAMS)
    robot = stub.FakeRobot(ros.node)
    clients = {name: ActionClient(ros.node, action, f'mission/{name}')
               for name, action in (('climb_to', ClimbTo), ('descend', Descend), ('inspect', Inspect),
                                    ('mount', Mount))}
    ros.spin_until(lambda: all(c.server_is_ready() for c in clients.values()), 20, 'mission_control actions')
    return proc, robot, clients


def test_climb_descend_cancel_and_refusals(launch, ros):
    proc, robot, clients = start(launch, ros)
    # a goal out of the protocol's bounds is rejected outright
    bad = Goal(ros, clients['climb_to'], ClimbTo.Goal(height=math.nan))
    assert not bad.handle.accepted
    # climb: feedback while climbing, success at the target
    g = Goal(ros, clients['climb_to'], ClimbTo.Goal(height=0.3))
    assert g.handle.accepted
    status, result = g.wait(30)
    assert status == GoalStatus.STATUS_SUCCEEDED, result
    assert result.success and result.state == 'holding' and abs(result.height - 0.3) < 0.05
    assert 'reached 0.3 m' in result.message
    assert g.feedback and all(f.state == 'climbing' and f.target_height == 0.3 for f in g.feedback)
    assert g.feedback[0].message.startswith('climbing to 0.3 m from ')          # the acceptance
    heights = [f.height for f in g.feedback]
    assert heights[-1] > heights[0] and g.feedback[-1].remaining < 0.3
    assert [c.name for c in g.feedback[-1].claws] == ['claw1', 'claw2', 'claw3', 'claw4']
    # a refused goal ends at once, aborted, with Mission Control's reason
    g = Goal(ros, clients['climb_to'], ClimbTo.Goal(height=0.1))
    status, result = g.wait()
    assert status == GoalStatus.STATUS_ABORTED and not result.success
    assert result.message.startswith('refused: target 0.1 m is not above the estimated height')
    # cancel: the climb holds where it is
    g = Goal(ros, clients['climb_to'], ClimbTo.Goal(height=5.0))
    ros.spin_until(lambda: g.feedback, 10, 'feedback')
    cancel = g.handle.cancel_goal_async()
    ros.spin_until(lambda: cancel.done(), 10, 'cancel response')
    assert len(cancel.result().goals_canceling) == 1
    status, result = g.wait()
    assert status == GoalStatus.STATUS_CANCELED and result.state == 'holding'
    # a General Control WARN while descending holds the robot: the goal is aborted with the report
    g = Goal(ros, clients['descend'], Descend.Goal())
    ros.spin_until(lambda: g.feedback, 10, 'descend feedback')
    robot.report(1, 'leg 2: support point not found, searching')
    status, result = g.wait()
    assert status == GoalStatus.STATUS_ABORTED and result.state == 'holding'
    assert 'support point not found' in result.message
    # then down to the ground
    status, result = Goal(ros, clients['descend'], Descend.Goal(height=0.0)).wait(30)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.state == 'idle' and 'on the ground' in result.message
    # mount refused on the surface, inspection refused without environmental_inspection: reasons kept
    status, result = Goal(ros, clients['mount'], Mount.Goal()).wait()
    assert status == GoalStatus.STATUS_ABORTED and 'already on the surface' in result.message
    status, result = Goal(ros, clients['inspect'], Inspect.Goal()).wait()
    assert status == GoalStatus.STATUS_ABORTED and 'environmental_inspection is not available' in result.message
    assert proc.stop() == 0


def test_control_and_gait_services(launch, ros):
    proc, robot, clients = start(launch, ros)
    control = ros.node.create_client(MissionCommand, 'mission/control')
    gait = ros.node.create_client(SetGait, 'mission/set_gait')
    g = Goal(ros, clients['climb_to'], ClimbTo.Goal(height=5.0))
    ros.spin_until(lambda: g.feedback, 10, 'feedback')
    # a gait change while climbing is refused with the reason
    res = ros.call(gait, SetGait.Request(gait='trot'))
    assert not res.success and 'needs the robot standing' in res.message and res.gait == 'walk'
    res = ros.call(gait, SetGait.Request(gait='gallop'))
    assert not res.success and "'gait' must be one of" in res.message
    # stop through the service ends the goal (aborted: not a cancel of it)
    res = ros.call(control, MissionCommand.Request(command='stop'))
    assert res.accepted and res.state == 'idle'
    status, result = g.wait()
    assert status == GoalStatus.STATUS_ABORTED and result.message == 'idle: stop command'
    res = ros.call(control, MissionCommand.Request(command='hold'))
    assert not res.accepted and 'no mission to hold' in res.message
    res = ros.call(control, MissionCommand.Request(command='reset', set_height=True, height=-1.0))
    assert not res.accepted and 'height' in res.message
    res = ros.call(control, MissionCommand.Request(command='fly'))
    assert not res.accepted and 'unknown command' in res.message
    # standing, the speed changes (the gait stays: General Control is not running to confirm one)
    res = ros.call(gait, SetGait.Request(gait='walk', speed=0.05))
    assert res.success and res.speed == 0.05
    assert proc.stop() == 0


def test_inspect_goal_returns_the_sample(launch, ros):
    proc, robot, clients = start(launch, ros)
    inspection = launch(executable('kamanbare_mission', 'environmental_inspection') + [
        '--ros-args', '-p', 'sample_period_s:=0.0', '-p', 'sample_every_m:=0.0'])
    stub.Sensors(ros.node)
    sample_now = ros.node.create_client(TakeSample, 'inspection/sample_now')
    sensors = {}

    def on_diag(msg):
        for d in msg.status:
            if d.name.startswith('environmental_inspection: '):
                sensors[d.name.split(': ', 1)[1]] = (d.level[0], {kv.key: kv.value for kv in d.values})
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    ros.spin_until(lambda: sample_now.service_is_ready(), 20, 'environmental_inspection')
    # a reading of each sensor, so the checks can pass
    ros.spin_until(lambda: all(sensors.get(n, (1, {}))[0] == 0 and sensors[n][1].get('readings', '0') != '0'
                               for n in ('temperature', 'humidity', 'illuminance')), 20,
                   f'an OK reading of each sensor on /diagnostics (last {sensors})')
    # Mission Control discovers the inspection service on its own: until it has, the goal is refused
    # with that reason; then it must succeed
    deadline = time.monotonic() + 30.0
    while True:
        g = Goal(ros, clients['inspect'], Inspect.Goal())
        status, result = g.wait(20)
        if 'environmental_inspection is not available' not in result.message or time.monotonic() > deadline:
            break
        ros.spin_for(0.5)                   # polling: ask again a little later
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result
    assert result.state == 'idle' and 'sample taken' in result.message
    s = result.sample
    assert s.trigger == 'request' and s.seq >= 1 and s.mission_state == 'inspecting'
    assert abs(s.temperature - 21.0) < 0.5 and 0.0 <= s.relative_humidity <= 1.0
    assert proc.stop() == 0 and inspection.stop() == 0
