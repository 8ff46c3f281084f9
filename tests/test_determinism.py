"""Determinism of the control chain in lockstep: the same run twice, the second with two CPU-bound
processes competing for the cores, gives the same ground-truth trajectory, bit for bit.

sim, actuators_control and general_control run as separate processes in lockstep (sim frame ->
general_control's references for the tick -> actuators_control's command for the tick -> the sim
steps), with the commands and parameters the graph file gives them in the walk scenario (message
rates, lockstep, control rates), walking on flat ground at the nominal speed from the start (no
command from outside the chain, so nothing arrives at a time that depends on the machine). The
lockstep timeouts are set far longer than any wait the load can cause: no tick is ever skipped, and
the test checks that none was. The competing load is two busy-looping processes the test starts
before and ends after its second run (by their PIDs, as every process a test starts).
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy

from kamanbare_bringup import graph as gr
from kamanbare_general_control.sensor_frame import FrameMsg

NS = '/kamanbare'
# walk from the start (no cmd_vel from outside the chain); waits no load reaches; diagnostics often
OVERRIDES = {'sim': {'lockstep_timeout': 60.0, 'diagnostics_period': 0.5},
             'actuators_control': {'lockstep_timeout': 30.0},
             'general_control': {'stand_until_cmd_vel': False, 'lockstep_timeout': 30.0}}
SIM_SECONDS = 4.0
BUSY = 'import time\nend = time.monotonic() + 600\nwhile time.monotonic() < end:\n    pass\n'


def stamp_ns(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def graph_commands():
    """{node: command} of the walk scenario's three core nodes, as the graph file has them."""
    plan = gr.resolve(gr.load_graph(), 'walk', {'record': False, 'comm_port': 0})
    assert plan.namespace == NS
    cmds = {}
    for n in plan.nodes:
        if n.name in OVERRIDES:
            assert n.parameters.get('lockstep') is True, f'{n.name}: the graph file runs it in lockstep'
            n.parameters.update(OVERRIDES[n.name])
            cmds[n.name] = n.command(gr.executable_path(n.package, n.executable))
    assert sorted(cmds) == sorted(OVERRIDES)
    return cmds


def one_run(launch, ros, tag):
    cmds = graph_commands()
    odom, diag, frames = {}, {}, []

    def on_odom(m):
        p, q = m.pose.pose.position, m.pose.pose.orientation
        odom[stamp_ns(m)] = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)

    def on_diag(m):
        for s in m.status:
            for kv in s.values:
                if kv.key in ('timeouts', 'lockstep_timeouts', 'skipped_time_gaps'):
                    diag[(s.name, kv.key)] = int(kv.value)
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    subs = [ros.node.create_subscription(Odometry, f'{NS}/ground_truth/odom', on_odom, reliable),
            ros.node.create_subscription(FrameMsg, f'{NS}/hardware/frame', frames.append, reliable),
            ros.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)]
    procs = [launch(cmds['sim'], name=f'sim-{tag}')]
    # the sim holds t = 0 (offering its frame again) until the controllers answer: the probe is
    # matched before the run starts, so it sees the whole trajectory
    ros.spin_until(lambda: frames, 120, f'the sim ({tag})')
    ros.spin_for(0.5)
    procs += [launch(cmds[name], name=f'{name}-{tag}') for name in ('actuators_control', 'general_control')]
    end_ns = int(SIM_SECONDS * 1e9)
    ros.spin_until(lambda: odom and max(odom) >= end_ns, 600, f'{SIM_SECONDS:g} s of sim time ({tag})')
    ros.spin_for(1.0)        # the diagnostics after the end
    for p in procs:
        assert p.proc.poll() is None, f'{p.name} died'
    for p in reversed(procs):
        p.stop()
    for s in subs:
        ros.node.destroy_subscription(s)
    return {k: v for k, v in odom.items() if k <= end_ns}, diag


def test_lockstep_trajectory_is_the_same_under_cpu_load(launch, ros):
    quiet, quiet_diag = one_run(launch, ros, 'quiet')
    busy = [launch([sys.executable, '-c', BUSY], name=f'busy{i}') for i in range(2)]
    try:
        loaded, loaded_diag = one_run(launch, ros, 'loaded')
        for b in busy:
            assert b.proc.poll() is None, 'the competing load ran throughout'
    finally:
        for b in busy:
            b.stop()
    # every pose after the start (the one at t = 0 is published before the probe may be matched)
    every = int(round(0.02 * 1e9))             # ground_truth/odom at 50 Hz
    want = list(range(every, int(SIM_SECONDS * 1e9) + 1, every))
    assert all(t in quiet and t in loaded for t in want), (len(quiet), len(loaded))
    common = want
    differ = [t for t in common if quiet[t] != loaded[t]]
    assert not differ, f'{len(differ)} of {len(common)} poses differ, first at t={differ[0] * 1e-9:.3f} s: ' \
                       f'{quiet[differ[0]]} vs {loaded[differ[0]]}'
    moved = quiet[common[-1]][0] - quiet[common[0]][0]
    assert moved > 0.05, f'the robot walked only {moved:.3f} m: not a run that shows anything'
    for d in (quiet_diag, loaded_diag):
        assert d and all(v == 0 for v in d.values()), d     # no lockstep timeout, no skipped gap
