"""Composed mode: the nodes in one process with one executor behave as the separate processes.

The walk scenario's three core nodes (the graph file's parameters, walking from the start, lockstep
timeouts far above any wait) run once as three processes and once composed per executor; the
ground-truth trajectory, seen from this test's own process (so the composed nodes' topics are
visible from outside), is the same bit for bit.
"""

import pathlib
import subprocess
import sys

from nav_msgs.msg import Odometry
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy

from kamanbare_bringup import graph as gr
from kamanbare_testing import child_env, executable

HERE = pathlib.Path(__file__).resolve().parent

CORE = ('sim', 'actuators_control', 'general_control')
SIM_SECONDS = 3.0
# no command from outside the chain (walk from the start); waits no load reaches
PARAMS = {'general_control': {'stand_until_cmd_vel': False, 'lockstep_timeout': 30.0},
          'actuators_control': {'lockstep_timeout': 30.0}, 'sim': {'lockstep_timeout': 60.0}}


def stamp_ns(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def process_commands():
    plan = gr.resolve(gr.load_graph(), 'walk', {'record': False, 'comm_port': 0})
    cmds = []
    for n in plan.nodes:
        if n.name in CORE:
            n.parameters.update(PARAMS[n.name])
            cmds.append((n.name, n.command(gr.executable_path(n.package, n.executable))))
    return cmds


def composed_command(executor):
    cmd = executable('kamanbare_bringup', 'composed') + ['--scenario', 'walk', '--only', ','.join(CORE),
                                                         '--executor', executor, '--hold', '3', '--set',
                                                         'record=false', '--set', 'comm_port=0']
    for node, params in PARAMS.items():
        cmd += [x for k, v in params.items() for x in ('--param', f'{node}.{k}={gr.format_param(v)}')]
    return cmd


def trajectory(launch, ros, cmds, tag, until_ns=None):
    """Ground-truth poses by stamp, from the first one the test's listener gets (under load it may be
    matched after the graph has run a while: lockstep makes every stamp's pose the same whenever it
    is heard) until ``SIM_SECONDS`` later, or until ``until_ns``."""
    odom = {}

    def on_odom(m):
        p, q = m.pose.pose.position, m.pose.pose.orientation
        odom[stamp_ns(m)] = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    sub = ros.node.create_subscription(Odometry, '/kamanbare/ground_truth/odom', on_odom,
                                       QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    procs = [launch(c, name=f'{name}-{tag}') for name, c in cmds]

    def done():
        if not odom:
            return False
        end = until_ns if until_ns is not None else min(odom) + int(SIM_SECONDS * 1e9)
        return max(odom) >= end
    ros.spin_until(done, 300, f'{SIM_SECONDS:g} s of sim time ({tag})')
    for p in procs:
        assert p.proc.poll() is None, f'{p.name} died'
    for p in reversed(procs):
        p.stop()
    ros.node.destroy_subscription(sub)
    return odom


@pytest.mark.graph
def test_composed_nodes_give_the_same_trajectory_as_processes(launch, ros):
    ref = trajectory(launch, ros, process_commands(), 'processes')
    for executor in ('events', 'single'):
        got = trajectory(launch, ros, [('composed', composed_command(executor))], executor, until_ns=max(ref))
        common = sorted(t for t in set(ref) & set(got) if t <= max(ref))
        # each listener may be matched a while after the start; from then on it misses no pose
        assert len(common) >= 0.5 * SIM_SECONDS / 0.02, (executor, len(ref), len(got), len(common))
        assert common == sorted(k for k in got if common[0] <= k <= max(ref)), executor
        differ = [t for t in common if ref[t] != got[t]]
        assert not differ, f'{executor}: {len(differ)} of {len(common)} poses differ, first at {differ[0] * 1e-9} s'


def test_unknown_node_or_parameter_is_a_clear_error():
    base = executable('kamanbare_bringup', 'composed')
    for args, text in ((['--only', 'sim,nosuch'], 'no such node'), (['--param', 'sim'], 'NODE.NAME=VALUE'),
                       (['--scenario', 'moon'], 'unknown scenario')):
        r = subprocess.run(base + args, capture_output=True, text=True, env=child_env(), timeout=60)
        assert r.returncode == 2 and text in r.stderr, (args, r.returncode, r.stderr[-500:])


@pytest.mark.graph
def test_runner_composed_runs_the_walk_mission_in_one_process(tmp_path):
    """scripts/run --composed: one 'composed' child (plus the recorder) instead of seven node processes."""
    import json
    out = tmp_path / 'run'
    r = subprocess.run([sys.executable, '-m', 'kamanbare_evaluation.runner', '--composed', '--scenario', 'walk',
                        '--set', 'distance=0.2', '--set', 'comm_port=0', '--no-record', '--quiet', '--out', str(out)],
                       capture_output=True, text=True, env=child_env(), timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['all_ready'] and summary['mission_ok'], summary.get('ended_by')
    assert set(summary['processes']['cpu_s']) == {'composed', 'runner'}
    commands = (out / 'commands.txt').read_text().splitlines()
    assert len(commands) == 1 and '--scenario walk' in commands[0] and '--set record=false' in commands[0]
    log = (out / 'logs' / 'composed.log').read_text()
    assert '7 nodes in one process' in log, log[-2000:]
