"""mission_control as a real process; the test process plays the rest of the robot."""

import importlib.util
import json
import math
import pathlib

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger

from kamanbare_testing import executable

_spec = importlib.util.spec_from_file_location('robot_stub', pathlib.Path(__file__).with_name('robot_stub.py'))
stub = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(stub)

PARAMS = ['--ros-args', '-p', 'speed_mps:=0.1', '-p', 'startup_grace_s:=5.0', '-p', 'silence_timeout_s:=0.6',
          '-p', 'status_rate_hz:=5.0']


def start(launch, ros, extra=()):
    proc = launch(executable('kamanbare_mission', 'mission_control') + PARAMS + list(extra))
    robot = stub.FakeRobot(ros.node)
    status = stub.StatusTopic(ros.node, 'mission/status')
    replies = stub.JsonTopic(ros.node, 'mission/reply', 1000)
    pub = ros.node.create_publisher(String, 'mission/command', 1000)
    ros.spin_until(lambda: status.last is not None and pub.get_subscription_count() > 0, 20, 'mission_control')
    counter = iter(range(1, 10 ** 6))

    def command(name, **args):
        rid = f't{next(counter)}'
        pub.publish(String(data=json.dumps({'id': rid, 'command': name, 'args': args})))
        return ros.spin_until(lambda: next((r for r in replies.items if isinstance(r, dict) and r.get('id') == rid),
                                           None), 10, f'reply to {name}')

    def wait_state(state, timeout=15.0, fragment=''):
        return ros.spin_until(lambda: status.last['state'] == state and fragment in status.last['reason']
                              and status.last, timeout, f'state {state} {fragment!r} (last {status.last})')
    return proc, robot, status, command, wait_state, pub, replies


def test_climb_to_height_from_gait_odometry_then_descend(launch, ros):
    proc, robot, status, command, wait_state, pub, replies = start(launch, ros)
    assert status.last['state'] == 'idle'
    rep = command('climb_to', height=0.3)
    assert rep['result']['accepted'] is True and rep['result']['state'] == 'climbing'
    ros.spin_until(lambda: robot.v > 0.09, 5, 'a positive cmd_vel')
    s = wait_state('holding', 20, 'reached 0.3')
    assert abs(s['height_m'] - 0.3) < 0.05
    assert s['odometry']['strides'] and sum(s['odometry']['strides']) > 4
    ros.spin_until(lambda: robot.v == 0.0, 5, f'a zero cmd_vel while holding (last {robot.v})')
    assert robot.v == 0.0                                  # holding: stand still
    # refused and invalid commands: a reason, nothing changes
    rep = command('hold')
    assert rep['error']['code'] == 'refused' and 'already holding' in rep['error']['message']
    rep = command('climb_to', height=-1)
    assert rep['error']['code'] == 'invalid_args'
    rep = command('subscribe', streams=['telemetry'])      # a Communication-only command
    assert rep['error']['code'] == 'unknown_command'
    rep = command('inspect')                               # no environmental_inspection running
    assert rep['error']['code'] == 'refused' and 'not available' in rep['error']['message']
    pub.publish(String(data='[{"id": "b1", "command": "hold"}, {"id": "b2", "command": "fly"}, 7]'))
    batch = ros.spin_until(lambda: next((r for r in replies.items if isinstance(r, list)), None), 5, 'batch reply')
    assert [r.get('id') for r in batch] == ['b1', 'b2', None]
    assert [r['error']['code'] for r in batch] == ['refused', 'unknown_command', 'invalid_request']
    pub.publish(String(data='{broken'))
    ros.spin_until(lambda: any(isinstance(r, dict) and r.get('id') is None and r['error']['code'] == 'parse_error'
                               for r in replies.items), 5, 'parse error reply')
    # the status service and a late subscriber of the latched topic
    client = ros.node.create_client(Trigger, 'mission/get_status')
    res = ros.call(client, Trigger.Request())
    full = json.loads(res.message)
    assert res.success and full['state'] == 'holding' and full['battery']['voltage'] > 12
    assert full['legs']['LEG1']['gripping'] in (True, False) and 'j11' in full['joints']
    late = stub.StatusTopic(ros.node, 'mission/status')
    ros.spin_until(lambda: late.items, 5, 'latched status for a late subscriber')
    # descend to the ground
    assert command('descend')['result']['state'] == 'descending'
    ros.spin_until(lambda: robot.v < -0.09, 5, 'a negative cmd_vel')
    s = wait_state('idle', 20, 'on the ground')
    assert abs(s['height_m']) < 0.05
    assert proc.stop() == 0


def test_reports_battery_silence_and_services(launch, ros):
    proc, robot, status, command, wait_state, pub, replies = start(launch, ros)
    command('climb_to', height=5.0)
    wait_state('climbing')
    robot.report(1, 'leg 2: support point not found, searching')
    s = wait_state('holding', 5, 'support point')
    assert s['reason'] == 'general_control: claws: leg 2: support point not found, searching'
    diag = s['last_report']
    assert diag['level'] == 'WARN'
    command('climb_to', height=5.0)
    wait_state('climbing')
    robot.report(2, 'obstacle: leg 1 blocked after 3 tries')
    wait_state('fault', 5, 'obstacle')
    ros.spin_until(lambda: robot.v == 0.0, 5, f'a zero cmd_vel in fault (last {robot.v})')
    assert robot.v == 0.0
    stop = ros.node.create_client(Trigger, 'mission/stop')
    res = ros.call(stop, Trigger.Request())
    assert res.success and 'still in fault' in res.message
    reset = ros.node.create_client(Trigger, 'mission/reset')
    assert ros.call(reset, Trigger.Request()).success
    wait_state('idle')
    # low battery while climbing: descend (the default low_battery_action)
    command('climb_to', height=5.0)
    ros.spin_until(lambda: status.last['height_m'] > 0.1, 10, 'some height')
    robot.voltage = 10.6
    wait_state('descending', 5, 'battery low')
    ros.spin_until(lambda: robot.v < 0, 5, 'descending cmd_vel')
    rep = command('climb_to', height=5.0)
    assert rep['error']['code'] == 'refused' and 'battery' in rep['error']['message']
    wait_state('idle', 20, 'on the ground')
    # silence of the actuators (joint_states) and general control (its /diagnostics): fault, reported
    robot.alive = False
    s = wait_state('fault', 5, 'silent')
    assert s['silent']
    res = ros.call(reset, Trigger.Request())
    assert not res.success and 'persists' in res.message
    assert proc.stop() == 0



def test_a_fall_seen_by_the_imu_faults_with_the_reason_and_invalidates_the_height(launch, ros):
    proc, robot, status, command, wait_state, pub, replies = start(launch, ros)
    heights, diags = [], {}
    ros.node.create_subscription(PointStamped, 'mission/height', lambda m: heights.append(m.point.z), 10)

    def on_diag(msg):
        for s in msg.status:
            if s.name.startswith('mission_control'):
                diags[s.name] = (s.level[0], s.message)
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    command('climb_to', height=5.0)
    ros.spin_until(lambda: (status.last['height_m'] or 0) > 0.1, 10, 'some height')
    assert status.last['height_valid'] is True and status.last['fall_detection']['fallen'] is False
    ros.spin_until(lambda: diags.get('mission_control: fall detection', (9,))[0] == 0, 5, 'fall detection OK')
    robot.falling = True                                   # the IMU reads free fall
    s = wait_state('fault', 5, 'fall detected')
    assert s['reason'].startswith('fall detected: free fall') and 'claws: ' in s['reason'], s['reason']
    assert s['height_valid'] is False and s['height_m'] is None and s['height_last_valid_m'] > 0.1
    assert s['height_invalid_reason'] == s['reason'] and s['fall']['cause'] == 'free fall'
    assert s['fall_detection']['fallen'] and 'fall' in s['faults']
    ros.spin_until(lambda: robot.v == 0.0, 5, f'a zero cmd_vel after the fall (last {robot.v})')
    assert robot.v == 0.0                                  # motion stops
    ros.spin_until(lambda: heights and math.isnan(heights[-1]), 5, 'the invalid marker (NaN) on mission/height')
    ros.spin_until(lambda: diags.get('mission_control: fall detection', (0,))[0] == 2
                   and diags.get('mission_control: mission', (0,))[0] == 2, 5, 'ERROR on /diagnostics')
    assert diags['mission_control: fall detection'][1].startswith('fall detected: free fall')
    rep = command('climb_to', height=5.0)
    assert rep['error']['code'] == 'refused' and 'reset first' in rep['error']['message']
    rep = command('reset')
    assert rep['error']['code'] == 'refused' and 'height estimate is invalid' in rep['error']['message']
    robot.falling = False                                  # back on the ground: the operator says so
    rep = command('reset', height=0.0)
    assert rep['result']['accepted'] and rep['result']['state'] == 'idle', rep
    s = wait_state('idle')
    assert s['height_valid'] is True and abs(s['height_m']) < 0.02 and not s['fall_detection']['fallen']
    ros.spin_until(lambda: math.isfinite(heights[-1]) and abs(heights[-1]) < 0.02, 5, 'a valid height again')
    assert proc.stop() == 0


def test_never_heard_is_a_fault_after_the_grace(launch, ros):
    proc = launch(executable('kamanbare_mission', 'mission_control') +
                  ['--ros-args', '-p', 'startup_grace_s:=1.0', '-p', 'silence_timeout_s:=0.5'])
    status = stub.StatusTopic(ros.node, 'mission/status')
    diags = {}
    ros.node.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: diags.update({x.name: (x.level[0], x.message) for x in m.status}), 10)
    ros.spin_until(lambda: status.last and status.last['state'] == 'fault', 15, 'fault from silence')
    assert 'never heard' in status.last['reason']
    # no imu either: fall detection is blind, and says so (WARN), without a fall
    ros.spin_until(lambda: diags.get('mission_control: fall detection', (0,))[0] == 1, 10, 'fall detection WARN')
    assert 'falls cannot be detected' in diags['mission_control: fall detection'][1]
    assert status.last['fall_detection']['fallen'] is False and status.last['height_valid'] is True
    assert proc.stop() == 0


def test_out_of_range_parameter_refused_at_start(launch):
    proc = launch(executable('kamanbare_mission', 'mission_control') + ['--ros-args', '-p', 'speed_mps:=5.0'])
    assert proc.proc.wait(20) != 0
    assert 'speed_mps' in proc.output()


def test_second_robot_namespace(launch, ros):
    """Relative names follow the namespace; /diagnostics stays absolute."""
    proc = launch(executable('kamanbare_mission', 'mission_control') + ['--ros-args', '-r', '__ns:=/kamanbare2'])
    status = stub.StatusTopic(ros.node, '/kamanbare2/mission/status')
    names = set()
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: names.update(s.name for s in m.status), 10)
    ros.spin_until(lambda: status.items and 'mission_control: mission' in names, 15, 'namespaced status, diagnostics')
    topics = dict(ros.node.get_topic_names_and_types())
    assert '/kamanbare2/cmd_vel' in topics and '/cmd_vel' not in topics
    assert proc.stop() == 0


def test_set_gait_sets_general_controls_gait_parameter(launch, ros):
    proc, robot, status, command, wait_state, pub, replies = start(launch, ros)
    gc = rclpy.create_node('general_control', context=ros.context)     # stands in for General Control's node
    gc.declare_parameter('gait', 'walk')
    gc.add_on_set_parameters_callback(lambda params: SetParametersResult(
        successful=all(p.value != 'bound' for p in params), reason='bound needs a level surface'))
    # first not spinning (a node still starting): its service is discovered but does not answer
    ros.spin_until(lambda: ros.node.get_service_names_and_types_by_node('general_control', '/') != [], 10,
                   'the stand-in general_control discovered')
    deadline = 30
    while 'did not answer' not in (rep := command('set_gait', gait='pace'))['error']['message']:
        assert 'not available' in rep['error']['message'], rep
        ros.spin_for(0.3)                                               # polling: ask again a little later
        deadline -= 1
        assert deadline > 0, rep
    assert status.last['gait'] == 'walk'
    ros.executor.add_node(gc)                                            # now it answers, late
    ros.spin_until(lambda: status.last['gait'] == 'pace', 10, 'the late gait change reported')
    assert gc.get_parameter('gait').value == 'pace'
    rep = command('set_gait', gait='trot')
    assert rep['result']['accepted'], rep
    assert gc.get_parameter('gait').value == 'trot'
    ros.spin_until(lambda: status.last['gait'] == 'trot', 5, 'gait in the status')
    rep = command('set_gait', gait='bound')
    assert rep['error']['code'] == 'refused' and 'level surface' in rep['error']['message']
    assert gc.get_parameter('gait').value == 'trot'
    command('climb_to', height=2.0)
    rep = command('set_gait', gait='walk')
    assert rep['error']['code'] == 'refused' and 'standing' in rep['error']['message']
    rep = command('set_gait', gait='trot', speed=0.05)                  # same gait, new speed: fine while moving
    assert rep['result']['accepted'] and 'trot at 0.05' in rep['result']['message']
    ros.spin_until(lambda: abs(robot.v - 0.05) < 1e-9, 5, 'the new speed on cmd_vel')
    ros.executor.remove_node(gc)
    gc.destroy_node()
    assert proc.stop() == 0


def test_sim_time_starting_late_is_not_silence(launch, ros):
    """Under use_sim_time the clock may start anywhere: the startup grace counts from the first tick."""
    proc = launch(executable('kamanbare_mission', 'mission_control') + [
        '--ros-args', '-p', 'use_sim_time:=true', '-p', 'startup_grace_s:=2.0', '-p', 'silence_timeout_s:=0.5'])
    status = stub.StatusTopic(ros.node, 'mission/status')
    clock_pub = ros.node.create_publisher(Clock, '/clock', 10)
    sim = {'ns': 1000 * 10 ** 9}

    def tick():
        sim['ns'] += 50 * 10 ** 6
        clock_pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=sim['ns']).to_msg()))
    ros.node.create_timer(0.05, tick)
    # nobody else is running: idle through the grace, then 'never heard' (not 1000 s of silence at once)
    ros.spin_until(lambda: status.last and status.last['stamp'] > 1000.5, 20, 'status in sim time')
    assert status.last['state'] == 'idle', status.last['reason']
    s = ros.spin_until(lambda: status.last['state'] == 'fault' and status.last, 20, 'fault after the grace')
    assert 'never heard' in s['reason'] and s['stamp'] > 1001.9
    assert float(s['reason'].split(' for ')[1].split(' s')[0]) < 5.0
    assert proc.stop() == 0


def test_killed_and_restarted_it_resumes_and_a_spoofed_battery_is_rejected(launch, ros, tmp_path):
    checkpoint = tmp_path / 'mission_control.json'
    extra = ['-p', f'checkpoint_file:={checkpoint}']
    proc, robot, status, command, wait_state, pub, replies = start(launch, ros, extra)
    inputs = []
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: inputs.extend(
        s for s in m.status if s.name == 'mission_control: inputs'), 50)
    command('climb_to', height=5.0)
    ros.spin_until(lambda: (status.last['height_m'] or 0) > 0.15, 15, 'some height')
    from sensor_msgs.msg import BatteryState
    spoof = ros.node.create_publisher(BatteryState, 'battery', 10)
    ros.spin_until(lambda: spoof.get_subscription_count() > 0, 10, 'mission_control subscribed to the spoofed battery')
    for _ in range(5):
        spoof.publish(BatteryState(voltage=-5.0, percentage=0.5))
        ros.spin_for(0.1)                                 # spaced readings, not a wait
    ros.spin_until(lambda: any('battery' in s.message for s in inputs), 10, 'the rejection reported')
    assert status.last['state'] == 'climbing', status.last['reason']
    ros.node.destroy_publisher(spoof)
    ros.spin_until(lambda: checkpoint.is_file() and json.loads(checkpoint.read_text())['height'] > 0.15, 5,
                   'a checkpoint with the height')
    proc.proc.kill()                                      # kill -9: no chance to save anything more
    proc.proc.wait(10)
    before = json.loads(checkpoint.read_text())
    again = launch(executable('kamanbare_mission', 'mission_control') + PARAMS + extra)
    s = ros.spin_until(lambda: status.last and 'resumed' in status.last['reason'] and status.last, 20,
                       'the restarted Mission Control')
    assert s['state'] == 'climbing' and s['target_height_m'] == 5.0
    assert s['height_m'] >= before['height'] - 1e-6
    ros.spin_for(1.5)                                     # longer than silence_timeout_s: nobody is silent
    assert status.last['state'] == 'climbing', status.last['reason']
    ros.spin_until(lambda: robot.v > 0.09, 5, 'climbing cmd_vel again')
    assert command('stop')['result']['state'] == 'idle'
    assert again.stop() == 0
