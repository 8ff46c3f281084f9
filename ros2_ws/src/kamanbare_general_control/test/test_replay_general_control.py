"""Replaying a recorded run's inputs into General Control reproduces its outputs.

Run 1 (recorded): a clock driver (stand-in for the sim: /clock in 5 ms steps, a cmd_vel)
drives ``general_control`` with use_sim_time; ``bag record`` records /clock, /cmd_vel and the
node's cpg/output and joint_references. Run 2 (replay): a fresh ``general_control`` gets only the
bag's /clock and /cmd_vel from ``bag play``; its outputs, matched by header.stamp, equal the
recorded ones. (Actuators Control: test_replay_actuators.py.)
"""

import pathlib
import sys

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from kamanbare_bag.bagformat import flushed_counts
from kamanbare_testing import executable, wait_for

HERE = pathlib.Path(__file__).resolve().parent
BAG = executable('kamanbare_bag', 'kamanbare-bag')

TS = get_typestore(Stores.ROS2_JAZZY)
# max_catchup 10 s: a tick that comes late because the node was descheduled (a loaded machine) is
# integrated, not skipped, so the CPG's state depends only on the replayed clock
GC_ARGS = ['--ros-args', '-p', 'use_sim_time:=true', '-p', 'max_catchup:=10.0']


def stamp_ns(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def test_replay_into_general_control_reproduces_outputs(launch, ros, tmp_path):
    from rclpy.qos import QoSProfile
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from kamanbare_interfaces.msg import CpgState

    # --- run 1, recorded
    bag = tmp_path / 'run'
    rec = launch(BAG + ['record', '/clock', '/cmd_vel', '/cpg/output',
                                                           '/joint_references', '-o', str(bag)], name='rec')
    wait_for(lambda: 'Recording to' in rec.output(), 30, 'the recorder')
    gc1 = launch(executable('kamanbare_general_control', 'general_control') + GC_ARGS, name='gc1')
    wait_for(lambda: "Subscribed to topic '/joint_references'" in rec.output()
             and "Subscribed to topic '/cpg/output'" in rec.output(), 40, 'the recorder to see general_control')
    driver = launch([sys.executable, str(HERE / 'clock_driver.py'), '--ticks', '360', '--wait-subs', '2'],
                    name='driver')
    wait_for(lambda: 'DONE' in driver.output(), 60, 'the clock driver')
    # every input on disk (the recorder flushes every second): the outputs, a few ms behind, are received
    inputs_sent = {'/clock': 360, '/cmd_vel': 1}
    wait_for(lambda: all(flushed_counts(str(bag)).get(t, 0) >= n for t, n in inputs_sent.items()), 30,
             'the recorder to flush every input')
    assert rec.stop() == 0
    gc1.stop()
    recorded = {'/cpg/output': {}, '/joint_references': {}}
    inputs = {'/clock': 0, '/cmd_vel': 0}
    clock_values = []
    with Reader(str(bag)) as r:
        for conn, _t, raw in r.messages():
            if conn.topic == '/cpg/output':        # kamanbare_interfaces/msg/CpgState
                m = deserialize_message(raw, CpgState)
                recorded[conn.topic][stamp_ns(m)] = (list(m.leg), np.array(m.output))
                continue
            m = TS.deserialize_cdr(raw, conn.msgtype)
            if conn.topic in recorded:
                recorded[conn.topic][stamp_ns(m)] = (list(m.name), np.array(m.position))
            else:
                inputs[conn.topic] += 1
                if conn.topic == '/clock':
                    clock_values.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec)
    assert inputs == {'/clock': 360, '/cmd_vel': 1}
    assert len(recorded['/cpg/output']) > 50, len(recorded['/cpg/output'])

    # --- run 2, replayed inputs into a fresh node
    got = {'/cpg/output': {}, '/joint_references': {}}
    ros.node.create_subscription(
        CpgState, '/cpg/output', lambda m: got['/cpg/output'].__setitem__(stamp_ns(m), (list(m.leg),
                                                                                      np.array(m.output))),
        QoSProfile(depth=1000))
    ros.node.create_subscription(
        JointState, '/joint_references', lambda m: got['/joint_references'].__setitem__(
            stamp_ns(m), (list(m.name), np.array(m.position))), QoSProfile(depth=1000))
    replayed_clock = []
    ros.node.create_subscription(Clock, '/clock', lambda m: replayed_clock.append(m.clock.sec * 1_000_000_000
                                                                                 + m.clock.nanosec),
                                 QoSProfile(depth=1000))
    gc2 = launch(executable('kamanbare_general_control', 'general_control') + GC_ARGS, name='gc2')
    ros.spin_until(lambda: ros.node.count_publishers('/joint_references') > 0
                   and ros.node.count_subscribers('/clock') >= 2 and ros.node.count_subscribers('/cmd_vel') >= 1,
                   40, 'general_control (replay) and its subscriptions')
    # the player waits for the node; the delay gives the test's own listener time to be matched too
    player = launch(BAG + ['play', str(bag), '--topics', '/clock', '/cmd_vel',
                                                              '--wait-for-subscribers', '20', '--delay', '3.0'],
                    name='play')
    ros.spin_until(lambda: player.proc.poll() is not None, 60, 'the replay to finish')
    ros.spin_until(lambda: replayed_clock and replayed_clock[-1] == clock_values[-1], 10, 'the last replayed /clock')
    assert player.proc.returncode == 0
    gc2.stop()
    # every input replayed, in order: the test's own listener may be matched a moment after the
    # node the player waits for (on a loaded machine, over a second), so it can miss the first ticks,
    # never a later one
    assert len(replayed_clock) >= 100, (len(replayed_clock), len(clock_values))
    assert replayed_clock == clock_values[len(clock_values) - len(replayed_clock):]

    # cpg/output is the integrated CPG (1 ms substeps whatever the tick length): equal to rounding.
    # joint_references also go through per-tick state (a first-order gain filter, the period
    # estimate from interpolated zero crossings), so a tick the executor merges under load (two
    # 5 ms steps taken as one 10 ms step) moves them slightly: up to 1.7e-3 rad was seen.
    for topic, tol in (('/cpg/output', 1e-6), ('/joint_references', 1e-2)):
        rec_t, rep_t = recorded[topic], got[topic]
        common = sorted(set(rec_t) & set(rep_t))
        assert len(common) >= max(50, 0.8 * min(len(rec_t), len(rep_t))), (topic, len(common), len(rec_t),
                                                                             len(rep_t))
        worst = 0.0
        for s in common:
            assert rec_t[s][0] == rep_t[s][0]
            worst = max(worst, float(np.max(np.abs(rec_t[s][1] - rep_t[s][1]))))
        assert worst <= tol, (topic, worst)
