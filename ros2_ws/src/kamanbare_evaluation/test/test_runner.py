"""The runner end to end: the whole graph as processes, the walk mission, a crash, SIGTERM, the run folder.

One run (about a minute on 2 shared cores): the walk scenario on flat ground in lockstep as fast as
the machine can, with a short walk (0.3 m of gait odometry) so the mission finishes in about 5 s
of sim time. While it runs the test SIGKILLs the communication node (its policy restarts it);
after the mission it sends SIGTERM, and then checks that every process is gone within the
deadline, that the bag is complete (read with rosbags, a reader the project did not write) and
that summary.json and the plots are there. Then the report is rebuilt from the bag alone.
"""

import json
import os
import pathlib
import re
import signal
import sys
import time

import pytest
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from kamanbare_interfaces.msg import MissionStatus
from kamanbare_mission.status_msg import to_dict as status_to_dict
from kamanbare_testing import child_env, wait_for

NS = '/kamanbare'
TS = get_typestore(Stores.ROS2_JAZZY)
STOP_DEADLINE_S = 15.0        # SIGTERM -> every child gone (nodes 5 s SIGINT + 2 s SIGTERM, then the recorder)
EXPECTED_TOPICS = ['/clock', '/diagnostics', f'{NS}/cpg/output', f'{NS}/joint_references', f'{NS}/joint_states',
                   f'{NS}/ground_truth/odom', f'{NS}/ground_truth/claws', f'{NS}/motor_commands', f'{NS}/battery',
                   f'{NS}/mission/status', f'{NS}/cmd_vel', f'{NS}/inspection/sample', f'{NS}/env/temperature']
PLOTS = ['cpg_output.png', 'gait.png', 'joint_tracking.png', 'height.png']


def runner_cmd(*args):
    return [sys.executable, '-m', 'kamanbare_evaluation.runner', *args]


def wait_output(proc, pattern, timeout):
    rx = re.compile(pattern, re.M)

    def seen():
        m = rx.search(proc.output())
        assert m or proc.proc.poll() is None, f'the runner ended (code {proc.proc.returncode}) before {pattern!r}'
        return m
    return wait_for(seen, timeout, f'{pattern!r} in the runner output', poll=0.2)


def gone(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.graph
def test_walk_scenario_end_to_end(launch, tmp_path):
    out = tmp_path / 'run'
    runner = launch(runner_cmd('--scenario', 'walk', '--duration', '0', '--set', 'comm_port=0', '--set',
                               'distance=0.3', '--after-mission', '600', '--out', str(out)), name='runner',
                    env=child_env())
    started = wait_output(runner, r'^\[run\] started (.*)$', 60)
    pids = {name: int(pid) for name, pid in re.findall(r'(\w+) \((\d+)\)', started.group(1))}
    assert set(pids) == {'recorder', 'sim', 'actuators_control', 'general_control', 'state_publisher',
                         'environmental_inspection', 'mission_control', 'communication'}
    wait_output(runner, r'^\[run\] every node is ready', 120)
    # output lines are prefixed with the node's name
    text = runner.output()
    assert re.search(r'^sim +\| .*sim ready: world flat', text, re.M), text[-3000:]
    assert re.search(r'^general_control +\| ', text, re.M)
    assert 'ROS_DOMAIN_ID=' + os.environ['ROS_DOMAIN_ID'] + ' (from the environment)' in text

    os.kill(pids['communication'], signal.SIGKILL)           # a crash: on-failure restarts it
    wait_output(runner, r'communication ended unexpectedly \(killed by SIGKILL\); restarting', 30)
    wait_output(runner, r'^\[run\] restarting communication \(1/3\)', 30)
    wait_output(runner, r'^\[run\] mission step 4/4 stop: ok', 150)

    t0 = time.monotonic()
    runner.proc.send_signal(signal.SIGTERM)
    wait_output(runner, r'^\[run\] all processes stopped in', STOP_DEADLINE_S + 5)
    stop_s = time.monotonic() - t0
    code = runner.proc.wait(90)                               # then the report from the bag
    text = runner.output()
    assert code == 0, text[-4000:]
    assert stop_s < STOP_DEADLINE_S, f'stopping took {stop_s:.1f} s'
    summary = json.loads((out / 'summary.json').read_text())
    all_pids = set(pids.values()) | {e['pid'] for e in summary['processes']['events'] if 'pid' in e}
    assert len(all_pids) == 9                                 # 8 nodes + the restarted communication
    assert all(gone(p) for p in all_pids), [p for p in all_pids if not gone(p)]
    print(f'stopped in {stop_s:.1f} s; {text.splitlines()[-1]}')

    # summary.json
    assert summary['scenario'] == 'walk' and summary['ended_by'] == 'SIGTERM received'
    assert summary['all_ready'] is True and summary['mission_ok'] is True
    assert [s['command'] for s in summary['mission_steps']] == ['set_gait', 'climb_to', 'inspect', 'stop']
    assert all(s['ok'] for s in summary['mission_steps'])
    assert summary['processes']['restarts'] == {'communication': 1}
    assert all(v.startswith('exit code') or 'SIG' in v for v in summary['processes']['stopped'].values())
    assert summary['processes']['stopped']['recorder'] == 'exit code 0'
    assert summary['forward_m'] > 0.15, summary['forward_m']
    assert abs(summary['sideways_m']) < 0.2
    assert summary['estimated_height']['max_m'] >= 0.28
    assert summary['speeds']['mean_forward_mps'] > 0
    assert len(summary['inspections']) >= 1
    assert any(r['trigger'] == 'request' for r in summary['inspections'])
    for r in summary['inspections']:
        assert 20.0 < r['temperature_c'] < 35.0 and 0.0 <= r['relative_humidity'] <= 1.0
    assert isinstance(summary['faults'], list)
    assert set(summary['joint_tracking']) >= {'j11', 'j21', 'j31', 'j41'}
    assert summary['joint_tracking']['j11']['rms_rad'] < 0.2
    assert summary['gait']['duty_factor']['LEG1'] > 0.5
    assert summary['final_state'] == 'idle'
    assert summary['mode'] == 'graph'
    # the job metrics from the bag's ground truth (kamanbare_evaluation.metrics)
    assert summary['min_gripping_claws'] is None and summary['slips'] == 0      # flat ground: no bark
    assert summary['falls'] == len(summary['fall_events'])
    assert summary['stalls_unreported'] == sum(not e['reported'] for e in summary['stall_events'])
    assert summary['body_lengths_per_s'] > 0 and summary['descent_speed_mps'] is None
    # the offline run of the same scenario writes the same keys
    off = tmp_path / 'offline'
    rep = launch(runner_cmd('--offline', '--scenario', 'walk', '--set', 'distance=0.3', '--out', str(off)),
                 name='offline', env=child_env())
    assert rep.proc.wait(300) == 0, rep.output()[-3000:]
    offline_summary = json.loads((off / 'summary.json').read_text())
    assert sorted(offline_summary) == sorted(summary)
    assert offline_summary['plots'] == PLOTS
    assert summary['plots'] == PLOTS
    for name in PLOTS:
        data = (out / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10000, name
    for name in pids:
        assert (out / 'logs' / f'{name}.log').stat().st_size > 0, name
    csv = (out / 'cpg_output.csv').read_text().splitlines()
    assert csv[0] == 't,H1,H2,H3,H4' and len(csv) - 1 == summary['topics'][f'{NS}/cpg/output']

    # the bag: complete and readable by rosbags, with every robot topic
    with Reader(str(out / 'bag')) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        for conn, _t, raw in r.messages(connections=[c for c in r.connections if c.topic == f'{NS}/mission/status']):
            assert conn.msgtype == 'kamanbare_interfaces/msg/MissionStatus'
            last_status = status_to_dict(deserialize_message(raw, MissionStatus))
    for topic in EXPECTED_TOPICS:
        assert counts.get(topic, 0) > 0, (topic, sorted(counts))
    assert last_status['state'] == 'idle'
    assert counts[f'{NS}/cpg/output'] == summary['topics'][f'{NS}/cpg/output']

    # the report again, from the bag alone (no graph running)
    again = tmp_path / 'again'
    rep = launch(runner_cmd('--report-only', str(out / 'bag'), '--out', str(again)), name='report', env=child_env())
    assert rep.proc.wait(90) == 0, rep.output()[-3000:]
    s2 = json.loads((again / 'summary.json').read_text())
    assert s2['forward_m'] == summary['forward_m'] and s2['inspections'] == summary['inspections']
    assert sorted(p.name for p in again.glob('*.png')) == sorted(PLOTS)
    assert 'mission_steps' not in s2                  # only the run knows them...
    (out / 'cpg_output.png').unlink()
    rep = launch(runner_cmd('--report-only', str(out / 'bag')), name='report-in-place', env=child_env())
    assert rep.proc.wait(90) == 0, rep.output()[-3000:]
    s3 = json.loads((out / 'summary.json').read_text())
    assert s3['mission_steps'] == summary['mission_steps']      # ...and a rebuild in place keeps them
    assert (out / 'cpg_output.png').exists()


def test_bad_arguments_fail_fast(launch, tmp_path):
    p = launch(runner_cmd('--scenario', 'moon', '--out', str(tmp_path / 'x')), name='runner', env=child_env())
    assert p.proc.wait(60) == 2
    assert 'unknown scenario' in p.output()
    p = launch(runner_cmd('--list'), name='runner-list', env=child_env())
    assert p.proc.wait(60) == 0
    listed = p.output()
    assert 'walk:' in listed and 'wall (default):' in listed
    assert not pathlib.Path(tmp_path / 'x' / 'bag').exists()
    script = pathlib.Path(__file__).resolve().parents[4] / 'scripts' / 'run'   # the README's first command
    p = launch([str(script), '--list'], name='scripts-run', env=child_env())
    assert p.proc.wait(120) == 0, p.output()[-2000:]
    assert 'wall (default):' in p.output()
    headless = child_env()
    headless.pop('DISPLAY', None)
    headless.pop('WAYLAND_DISPLAY', None)
    p = launch(runner_cmd('--gui', '--out', str(tmp_path / 'y')), name='runner-gui', env=headless)
    assert p.proc.wait(60) == 2
    assert '--gui needs a display' in p.output()


@pytest.mark.graph
def test_ctrl_c_in_a_terminal_stops_the_graph(launch, tmp_path):
    """Ctrl-C sends SIGINT to the terminal's foreground process group: the runner's. The nodes are in
    their own sessions, so only the runner gets it and stops them in order."""
    out = tmp_path / 'idle'
    runner = launch(runner_cmd('--scenario', 'idle', '--no-record', '--set', 'comm_port=0', '--out', str(out)),
                    name='runner-idle', env=child_env(), start_new_session=True)
    started = wait_output(runner, r'^\[run\] started (.*)$', 60)
    pids = [int(p) for p in re.findall(r'\((\d+)\)', started.group(1))]
    assert len(pids) == 7                                     # no recorder with --no-record
    assert all(os.getpgid(p) != os.getpgid(runner.pid) for p in pids)
    wait_output(runner, r'^\[run\] every node is ready', 120)
    t0 = time.monotonic()
    os.killpg(runner.pid, signal.SIGINT)
    code = runner.proc.wait(STOP_DEADLINE_S + 30)
    assert code == 0, runner.output()[-3000:]
    assert time.monotonic() - t0 < STOP_DEADLINE_S + 10
    assert all(gone(p) for p in pids)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ended_by'] == 'SIGINT received' and summary['mission_ok'] is None
    assert not (out / 'bag').exists()


def test_a_parameter_no_node_declares_is_an_error_not_ignored(launch, tmp_path):
    """ROS drops a -p parameter the node does not declare; the runner asks every node and refuses."""
    import yaml

    from kamanbare_bringup import graph as gr
    graph = yaml.safe_load(gr.default_graph_path().read_text())           # the installed graph description
    graph['scenarios']['idle']['nodes'] = {'general_control': {'no_such_gain': 1.5}}
    path = tmp_path / 'graph.yaml'
    path.write_text(yaml.safe_dump(graph))
    out = tmp_path / 'run'
    runner = launch(runner_cmd('--graph', str(path), '--scenario', 'idle', '--no-record', '--set', 'comm_port=0',
                               '--quiet', '--out', str(out)), name='runner-undeclared', env=child_env())
    code = runner.proc.wait(180)
    text = runner.output()
    assert code == 2, text[-3000:]
    assert '[run] error: parameters the nodes would ignore: general_control does not declare no_such_gain' in text
    summary = json.loads((out / 'summary.json').read_text())
    assert 'no_such_gain' in summary['ended_by']
