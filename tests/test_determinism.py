"""Determinism of the control chain in lockstep: the same run twice, the second with two CPU-bound
processes competing for the cores, gives the same ground-truth trajectory, bit for bit.

sim, actuators_control and general_control run as separate processes in lockstep (sim frame ->
general_control's references for the tick -> actuators_control's command for the tick -> the sim
steps), walking on flat ground at the nominal speed from the start (no command from outside the
chain, so nothing arrives at a time that depends on the machine). The lockstep timeouts are far
longer than any wait the load can cause: no tick is ever skipped, and the test checks that none
was. The competing load is two busy-looping processes the test starts before and ends after its
second run.
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from kamanbare_testing import executable

NS = '/kamanbare'
SIM_SECONDS = 4.0
BUSY = 'import time\nend = time.monotonic() + 600\nwhile time.monotonic() < end:\n    pass\n'


def stamp_ns(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def one_run(launch, ros, tag):
    ros_args = ['--ros-args', '-r', f'__ns:={NS}']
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
            ros.node.create_subscription(JointState, f'{NS}/hardware/frame', frames.append, reliable),
            ros.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)]
    procs = [launch(executable('kamanbare_sim', 'sim') + ros_args + [
        '-p', 'world:=flat', '-p', 'real_time_factor:=0.0',
        '-p', 'lockstep_timeout:=60.0', '-p', 'diagnostics_period:=0.5'], name=f'sim-{tag}')]
    # the sim holds t = 0 (offering its frame again) until the controllers answer: the probe is
    # matched before the run starts, so it sees the whole trajectory
    ros.spin_until(lambda: frames, 120, f'the sim ({tag})')
    ros.spin_for(0.5)
    procs += [
        launch(executable('kamanbare_actuators', 'actuators_control') + ros_args + [
            '-p', 'use_sim_time:=true', '-p', 'lockstep:=true', '-p', 'lockstep_timeout:=30.0'],
            name=f'actuators_control-{tag}'),
        launch(executable('kamanbare_general_control', 'general_control') + ros_args + [
            '-p', 'use_sim_time:=true', '-p', 'lockstep:=true', '-p', 'lockstep_timeout:=30.0',
            '-p', 'output_rate:=20.0'],
            name=f'general_control-{tag}'),
    ]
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
