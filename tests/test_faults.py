"""Faults and bad input (marker ``faults``): every input surface refused at the edge, every node killed.

``test_bad_inputs_at_every_edge``: sim (flat, lockstep), actuators_control, general_control and
mission_control as processes, the robot standing and Mission Control idle. The test throws bad
data at each input surface (topics, the mission command channel, parameters): non-finite, out of
range, wrong length, oversized, stray stamps, spoofed readings. Then: no process ended (crashes 0),
the robot did not move (ground truth: the stray joint_references flood is dropped), Mission Control
is not in fault (the -5 V battery is rejected), every node reports its rejections on /diagnostics.

``test_kill_each_node_during_a_wall_climb``: the runner (graph file, its restart policies) climbs
the bark wall; while it climbs, the test kills with SIGKILL the recorder, communication,
environmental_inspection, actuators_control, general_control and mission_control in turn (each
once it is back from the previous kill), and general_control and mission_control once more when the
descent starts within the run (capped at 100 s of sim time). Then: no fall (the sim's ground truth), the mission ends
safely or recovers, every killed node was restarted, and the bag is readable, with at most one
gap (the recorder's: from its last flush to its restart) and every topic recorded after it.

Both print their numbers (bad inputs per surface, crashes, falls, data lost); the README keeps the table.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import sys
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import BatteryState, Imu, JointState
from std_msgs.msg import String

from kamanbare_description.names import CHANNELS
from kamanbare_general_control.sensor_frame import FrameMsg
from kamanbare_interfaces.msg import MissionStatus
from kamanbare_mission.status_msg import to_dict as status_to_dict
from kamanbare_testing import child_env, executable, wait_for

pytestmark = pytest.mark.faults
NS = '/kamanbare'


def js(names, position=(), velocity=(), effort=(), stamp_ns=0):
    m = JointState()
    m.header.stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    m.name, m.position, m.velocity, m.effort = list(names), list(position), list(velocity), list(effort)
    return m


def joint_junk():
    """Bad JointState payloads, each with its reason."""
    ch = list(CHANNELS)
    return [
        ('wrong length', js(ch, [0.0] * 15, [0.0] * 15, [0.0] * 15)),
        ('NaN', js(ch, [math.nan] * 16, [math.nan] * 16, [0.0] * 16)),
        ('infinity', js(ch, [math.inf] * 16, [0.0] * 16, [0.0] * 16)),
        ('1e308', js(ch, [1e308] * 16, [1e308] * 16, [1e308] * 16)),
        ('-1e308', js(ch, [-1e308] * 16, [0.0] * 16, [0.0] * 16)),
        ('unknown names', js(['x'] * 16, [0.0] * 16, [0.0] * 16, [0.0] * 16)),
        ('duplicate names', js([ch[0]] * 16, [0.0] * 16, [0.0] * 16, [0.0] * 16)),
        ('oversized', js(ch * 6250, [0.0] * 100_000, [0.0] * 100_000, [0.0] * 100_000)),
        ('empty', js([], [], [], [])),
    ]


def frame_junk():
    """The same bad payloads as sensor frames (switches as many as the positions, a switch state
    outside -1..1 for the one-end-beyond case)."""
    out = []
    for reason, m in joint_junk():
        f = FrameMsg(name=list(m.name), position=list(m.position))
        f.header = m.header
        f.switches = [5 if reason == '1e308' else 0] * len(m.position)
        out.append(f)
    return out


def param(name, kind, value):
    v = ParameterValue(type=kind)
    setattr(v, {ParameterType.PARAMETER_DOUBLE: 'double_value', ParameterType.PARAMETER_INTEGER: 'integer_value',
                ParameterType.PARAMETER_STRING: 'string_value',
                ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value'}[kind], value)
    return Parameter(name=name, value=v)


D, INT, S, DA = (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_STRING,
               ParameterType.PARAMETER_DOUBLE_ARRAY)
BAD_PARAMS = {
    'general_control': [param('feed', DA, [1e308] * 8), param('feed', DA, [math.nan] * 8), param('feed', DA, [0.0]),
                        param('max_tries', INT, 0), param('tr', D, -1.0), param('tr', D, math.inf),
                        param('surface', S, 'bark'), param('surface', S, 'ice'), param('gait', S, 'gallop'),
                        param('cmd_vel_timeout', D, 1e308), param('integration_step', D, 5e-324)],
    'sim': [param('real_time_factor', D, 5e-324), param('real_time_factor', D, -1.0),
            param('real_time_factor', D, math.nan), param('lockstep_timeout', D, 0.0)],
    'actuators_control': [param('hip.kp', D, -1.0), param('hip.kp', D, 1e308), param('watchdog_timeout', D, 0.0),
                          param('vel_filter', D, math.nan)],
    'mission_control': [param('speed_mps', D, 5.0), param('max_height_m', D, 1e308)],
}


def start_chain(launch):
    ros_args = ['--ros-args', '-r', f'__ns:={NS}']
    procs = {
        'sim': launch(executable('kamanbare_sim', 'sim') + ros_args + [
            '-p', 'world:=flat', '-p', 'real_time_factor:=0.0', '-p', 'lockstep:=true', '-p', 'lockstep_timeout:=2.0',
            '-p', 'diagnostics_period:=0.5'], name='sim'),
        'actuators_control': launch(executable('kamanbare_actuators', 'actuators_control') + ros_args + [
            '-p', 'use_sim_time:=true', '-p', 'lockstep:=true', '-p', 'lockstep_timeout:=1.0'],
            name='actuators_control'),
        'general_control': launch(executable('kamanbare_general_control', 'general_control') + ros_args + [
            '-p', 'use_sim_time:=true', '-p', 'stand_until_cmd_vel:=true', '-p', 'lockstep:=true'],
            name='general_control'),
        'mission_control': launch(executable('kamanbare_mission', 'mission_control') + ros_args + [
            '-p', 'use_sim_time:=true', '-p', 'silence_timeout_s:=600.0', '-p', 'startup_grace_s:=600.0'],
            name='mission_control'),
    }
    return procs


def test_bad_inputs_at_every_edge_are_refused_without_a_crash_or_motion(launch, ros):
    procs = start_chain(launch)
    n = ros.node
    odom, status, inputs, sim_cmd = [], [], {}, {}
    n.create_subscription(Odometry, f'{NS}/ground_truth/odom', odom.append, 100)
    n.create_subscription(MissionStatus, f'{NS}/mission/status', lambda m: status.append(status_to_dict(m)), 10)

    def on_diag(msg):
        for s in msg.status:
            if s.name.endswith(': inputs'):
                inputs[s.name.split(':')[0].rsplit('/', 1)[-1]] = {kv.key: kv.value for kv in s.values}
            elif s.name.endswith('sim: motor_commands'):
                sim_cmd.update({kv.key: kv.value for kv in s.values})
    n.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    ros.spin_until(lambda: len(odom) > 20 and status, 120, 'the chain running (ground truth, mission status)')
    stamp = lambda m: m.header.stamp.sec + m.header.stamp.nanosec * 1e-9  # noqa: E731
    t_running = stamp(odom[-1])
    ros.spin_until(lambda: stamp(odom[-1]) >= t_running + 2.0, 120, '2 s of sim time standing still (settled)')
    p0 = odom[-1].pose.pose.position
    t_start = stamp(odom[-1])

    pubs = {}

    def pub(topic, mtype, qos=100):
        if topic not in pubs:
            pubs[topic] = n.create_publisher(mtype, topic if topic.startswith('/') else f'{NS}/{topic}', qos)
            ros.spin_until(lambda: pubs[topic].get_subscription_count() > 0, 30, f'a reader of {topic}')
        return pubs[topic]
    sent = {}

    def send(surface, topic, mtype, messages, repeat=1):
        p = pub(topic, mtype)
        for _ in range(repeat):
            for m in messages:
                p.publish(m)
                sent[surface] = sent.get(surface, 0) + 1
            ros.spin_for(0.02)                            # the repeats spread out a little, not a wait

    junk = [m for _, m in joint_junk()]
    send('hardware/frame (general_control, actuators_control)', 'hardware/frame', FrameMsg, frame_junk(), 5)
    send('joint_states (general_control, mission_control)', 'joint_states', JointState, junk, 5)
    # stray references: a flood at stamps that are not the lockstep tick, with values that would move the robot
    stray = [js(CHANNELS, [0.9, -0.5, 0.8, 1.2] * 4, stamp_ns=k * 7) for k in range(100)]        # long past
    stray += [js(CHANNELS, [0.9, -0.5, 0.8, 1.2] * 4, stamp_ns=10**15 + k * 7_000_000) for k in range(100)]
    send('joint_references (actuators_control)', 'joint_references', JointState, junk + stray, 3)
    cmds = junk + [js(CHANNELS, effort=[0.5] * 16, stamp_ns=0), js(CHANNELS, effort=[1.5] * 16, stamp_ns=10**15)]
    send('motor_commands (sim)', 'motor_commands', JointState, cmds, 5)
    tw = []
    for v, w in ((math.nan, 0.0), (math.inf, 0.0), (1e308, 0.0), (0.0, -1e308), (5.0, 0.0)):
        t = Twist()
        t.linear.x, t.angular.z = v, w
        tw.append(t)
    send('cmd_vel (general_control)', 'cmd_vel', Twist, tw, 10)
    batt = [BatteryState(voltage=-5.0, percentage=0.5), BatteryState(voltage=3e38, percentage=0.5),
            BatteryState(voltage=12.0, percentage=5.0), BatteryState(voltage=-math.inf, percentage=math.nan)]
    send('battery (mission_control)', 'battery', BatteryState, batt, 10)
    imus = []
    for x in (math.nan, math.inf, 1e308):
        m = Imu()
        m.linear_acceleration.z = x
        m.angular_velocity.x = x
        imus.append(m)
    send('imu (mission_control)', 'imu', Imu, imus, 10)
    commands = ['{"id":1,"command":"climb_to","args":{"height":1' + '0' * 400 + '}}', '[' * 10_000,
                '{"id":2,"command":"climb_to","args":{"height":NaN}}', '{"id":3,"command":"fly"}',
                json.dumps([{'id': k, 'command': 'hold'} for k in range(1000)]), 'null', '{"id":4}']
    send('mission/command (mission_control)', 'mission/command', String, [String(data=c) for c in commands], 5)
    big = DiagnosticArray(status=[DiagnosticStatus(name='general_control: cpg', level=DiagnosticStatus.ERROR,
                                                   message='spoof')] * 100)
    send('/diagnostics (mission_control)', '/diagnostics', DiagnosticArray, [big], 5)
    for node, params in BAD_PARAMS.items():
        client = n.create_client(SetParameters, f'{NS}/{node}/set_parameters')
        for prm in params:
            (r,) = ros.call(client, SetParameters.Request(parameters=[prm])).results
            assert not r.successful, f'{node} accepted {prm.name}'
            assert r.reason, f'{node}: {prm.name} refused without a reason'
            sent[f'parameters ({node})'] = sent.get(f'parameters ({node})', 0) + 1
    t_flood = stamp(odom[-1])
    # the chain goes on after the flood (lockstep: the sim steps only when its commands come): 3 s of sim
    # time, in which any reference or command that got through would have moved the robot
    ros.spin_until(lambda: stamp(odom[-1]) > t_flood + 3.0, 180, '3 s of sim time after the bad inputs')
    # the reports (once a second while there are new rejections, then only once more: no event marks the last)
    ros.spin_for(1.5)

    crashes = {name: p.proc.poll() for name, p in procs.items() if p.proc.poll() is not None}
    p1 = odom[-1].pose.pose.position
    moved = math.dist((p0.x, p0.y, p0.z), (p1.x, p1.y, p1.z))
    print('\nbad inputs per surface (all refused):')
    for surface, count in sent.items():
        print(f'  {surface:55s} {count:6d}')
    print(f'crashes {len(crashes)}, robot moved {moved * 1000:.1f} mm in {stamp(odom[-1]) - t_start:.2f} s '
          f'of sim time, mission state {status[-1]["state"]}; rejections reported: '
          + ', '.join(f'{k} {v.get("rejected_total")}' for k, v in sorted(inputs.items()))
          + f', sim motor_commands rejected {sim_cmd.get("rejected")} stale {sim_cmd.get("stale")}')
    assert not crashes, crashes
    assert moved < 0.01, f'the robot moved {moved:.3f} m'
    assert status[-1]['state'] == 'idle', status[-1]['reason']
    assert status[-1]['battery']['status'] != 'critical'
    for node in ('general_control', 'actuators_control', 'mission_control'):
        assert int(inputs.get(node, {}).get('rejected_total', 0)) > 0, f'{node} reported no rejection: {inputs}'
    # (not every message sent is counted: the readers of the tick's messages keep all (docs/interfaces.md),
    # but this test's publishers keep the last 100, and the other readers keep-last, when a flood outruns them)
    assert int(inputs['actuators_control'].get('rejected.topic joint_references', 0)) > 0
    assert int(sim_cmd.get('rejected', 0)) > 0


# ---- kill -9 during a wall climb ---------------------------------------------------------------

KILL_ORDER = ('recorder', 'communication', 'environmental_inspection', 'actuators_control', 'general_control',
              'mission_control')


# the line each node logs once it has set itself up (the runner prefixes it with the node's name)
STARTED_LINE = {'recorder': r'Recording to', 'communication': r'listening on',
                'environmental_inspection': r'environmental inspection: every', 'actuators_control': r'channels ready',
                'general_control': r'CPG .* gait ', 'mission_control': r'mission control ready'}


def wait_output(proc, pattern, timeout, start=0):
    rx = re.compile(pattern, re.M)

    def seen():
        m = rx.search(proc.output(), start)
        assert m or proc.proc.poll() is None, f'the runner ended (code {proc.proc.returncode}) before {pattern!r}'
        return m
    return wait_for(seen, timeout, f'{pattern!r} in the runner output', poll=0.2)


def wait_restarted(proc, name, start):
    """Position after the restarted node's start-up line, printed after ``start``."""
    return wait_output(proc, rf'^{name} *\| .*{STARTED_LINE[name]}', 120, start).end()


def child_pid(parent: int, name: str):
    """The PID of the runner's child process running node ``name`` (the runner's own children only)."""
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as fh:
                ppid = int(fh.read().rsplit(')', 1)[1].split()[1])
            with open(f'/proc/{entry}/cmdline', 'rb') as fh:
                cmd = fh.read().split(b'\0')
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent and any(part.endswith(f'/{name}'.encode()) for part in cmd):
            return int(entry)
    return None


def test_kill_each_node_during_a_wall_climb(launch, tmp_path):
    out = tmp_path / 'run'
    runner = launch([sys.executable, '-m', 'kamanbare_evaluation.runner', '--scenario', 'wall', '--set', 'height=0.2',
                     '--set', 'inspect_every=0.1', '--duration', '100', '--after-mission', '2',
                     '--out', str(out)], name='runner', env=child_env())
    started = wait_output(runner, r'^\[run\] started (.*)$', 120)
    pids = {name: int(pid) for name, pid in re.findall(r'(\w+) \((\d+)\)', started.group(1))}
    assert set(KILL_ORDER) <= set(pids), pids
    wait_output(runner, r'^\[run\] every node is ready', 240)
    pos = wait_output(runner, r'mission step \d+/\d+ climb_to [0-9.]+: sent', 120).end()
    killed = []
    for name in KILL_ORDER:
        text = runner.output()
        if re.search(r'^\[run\] mission (done|failed)|^\[run\] stopping', text, re.M):
            break                                        # the mission ended before every kill: still judged
        os.kill(pids[name], signal.SIGKILL)
        killed.append(name)
        pos = wait_output(runner, rf'^\[run\] restarting {name} \(1/3\)', 60, pos).end()
        pos = wait_restarted(runner, name, pos)          # back at work before the next kill
    # and during the descent, if the run gets there: general_control and mission_control once more
    descent = []
    m = re.compile(r'^\[run\] mission step \d+/\d+ descend [0-9.]+: sent', re.M)
    while runner.proc.poll() is None and not descent:
        if m.search(runner.output(), pos):
            for name in ('general_control', 'mission_control'):
                pid = child_pid(runner.pid, name)
                if pid is None or runner.proc.poll() is not None:
                    break
                os.kill(pid, signal.SIGKILL)
                descent.append(name)
                pos = wait_output(runner, rf'^\[run\] restarting {name} \(2/3\)', 60, pos).end()
                pos = wait_restarted(runner, name, pos)
            break
        time.sleep(0.5)
    code = runner.proc.wait(900)
    text = runner.output()
    summary = json.loads((out / 'summary.json').read_text())
    restarts = summary['processes']['restarts']
    from kamanbare_bag.bagformat import verify_bag
    bag = verify_bag(str(out / 'bag'))                   # readable: every file's records, CRCs, footer
    gaps = summary['data_gaps']
    lost_s = sum(g['to_s'] - g['from_s'] for g in gaps)
    print(f'\nkilled with SIGKILL: {", ".join(killed)} (climbing), {", ".join(descent) or "none"} (descending); '
          f'restarts {restarts}; exit code {code}; falls '
          f'{summary["falls"]}; mission_ok {summary["mission_ok"]} ({summary.get("mission_failed_because")}); '
          f'final state {summary.get("final_state")}, claws at the end {summary.get("claw_states_end")}; bag '
          f'{len(bag.scans)} files, {bag.message_count} messages, data lost: {len(gaps)} gap(s), {lost_s:.2f} s of '
          f'sim time {gaps}; height gain {summary.get("height_gain_m")}')
    assert len(killed) >= 4, f'the mission ended before the kills: {killed}\n{text[-3000:]}'
    assert summary['falls'] == 0, summary['fall_events']
    for name in killed:
        assert restarts.get(name) == 1 + descent.count(name), (name, restarts)
    # the mission ends safely or recovers: done, or stopped with the robot held by at least three claws and
    # no fault caused by the kills (a silent node, a lost checkpoint)
    claws_end = summary.get('claw_states_end') or {}
    held = sum(1 for v in claws_end.values() if v == 'gripping')
    if not summary['mission_ok']:
        assert held >= 3, claws_end
        faults = ' '.join(f['message'] for f in summary.get('faults', []) if f['name'].startswith('mission_control'))
        assert 'silent' not in faults and 'never heard' not in faults, faults
    if 'mission_control' in killed:                      # it resumed from its checkpoint, not from idle at 0 m
        assert 'resumed from the checkpoint' in (out / 'logs' / 'mission_control.log').read_text()
    assert len(gaps) <= 1, gaps                          # the recorder's gap only
    assert len(bag.scans) == (2 if 'recorder' in killed else 1)
    for topic in (f'{NS}/ground_truth/odom', f'{NS}/joint_states', f'{NS}/mission/status', '/diagnostics'):
        assert bag.topics[topic]['count'] > 0, topic
