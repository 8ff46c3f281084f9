"""Replaying a recorded run's sensor topics into Actuators Control reproduces its outputs.

Run 1 (recorded): a sensor driver (stand-in for the sim: the URDF on the latched
robot_description, one joint_references and one switches frame, then 300 potentiometer frames every 20 ms)
drives ``actuators_control``; ``bag record`` records the inputs and its motor_commands and
joint_states. Run 2: a fresh ``actuators_control`` gets only the bag's inputs from ``bag play``
(the latched robot_description replayed transient local); its outputs, matched by stamp, equal
the recorded ones.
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
INPUTS = ['/robot_description', '/joint_references', '/hardware/switches', '/hardware/potentiometers']
OUTPUTS = ['/motor_commands', '/joint_states']
AC_ARGS = ['--ros-args', '-p', 'watchdog_timeout:=10.0']  # references are sent once, before the frames


def key(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def fields(m):
    return list(m.name), np.array(m.position), np.array(m.velocity), np.array(m.effort)


def test_replay_into_actuators_control_reproduces_outputs(launch, ros, tmp_path):
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    bag = tmp_path / 'run'
    rec = launch(BAG + ['record', *INPUTS, *OUTPUTS, '-o', str(bag)], name='rec')
    wait_for(lambda: 'Recording to' in rec.output(), 30, 'the recorder')
    ac1 = launch(executable('kamanbare_actuators', 'actuators_control') + AC_ARGS, name='ac1')
    wait_for(lambda: all(f"Subscribed to topic '{t}'" in rec.output() for t in OUTPUTS), 40,
             'the recorder to see actuators_control')
    driver = launch([sys.executable, str(HERE / 'sensor_driver.py'), '--wait-subs', '2'], name='driver')
    wait_for(lambda: 'DONE' in driver.output(), 60, 'the sensor driver')
    # every input on disk (the recorder flushes every second): the outputs, a few ms behind, are received
    inputs_sent = {'/hardware/potentiometers': 300}
    wait_for(lambda: all(flushed_counts(str(bag)).get(t, 0) >= n for t, n in inputs_sent.items()), 30,
             'the recorder to flush every input')
    assert rec.stop() == 0
    ac1.stop()
    recorded = {t: {} for t in OUTPUTS}
    pots = []
    with Reader(str(bag)) as r:
        for conn, _t, raw in r.messages():
            if conn.topic in OUTPUTS:
                m = TS.deserialize_cdr(raw, conn.msgtype)
                recorded[conn.topic][key(m)] = fields(m)
            elif conn.topic == '/hardware/potentiometers':
                pots.append(key(TS.deserialize_cdr(raw, conn.msgtype)))
    assert len(pots) == 300

    got = {t: {} for t in OUTPUTS}
    for topic in OUTPUTS:
        ros.node.create_subscription(JointState, topic,
                                     lambda m, topic=topic: got[topic].__setitem__(key(m), fields(m)),
                                     QoSProfile(depth=1000))
    replayed_pots = []
    ros.node.create_subscription(JointState, '/hardware/potentiometers', lambda m: replayed_pots.append(key(m)),
                                 QoSProfile(depth=1000))
    ac2 = launch(executable('kamanbare_actuators', 'actuators_control') + AC_ARGS, name='ac2')
    ros.spin_until(lambda: ros.node.count_publishers('/motor_commands') > 0
                   and all(ros.node.count_subscribers(t) >= 1 + (t == '/hardware/potentiometers') for t in INPUTS),
                   40, 'actuators_control (replay) and its subscriptions')
    # the player waits for the node; the delay gives the test's own listener time to be matched too
    player = launch(BAG + ['play', str(bag), '--topics', *INPUTS,
                                                              '--wait-for-subscribers', '20', '--delay', '3.0'],
                    name='play')
    ros.spin_until(lambda: player.proc.poll() is not None, 60, 'the replay to finish')
    ros.spin_until(lambda: replayed_pots and replayed_pots[-1] == pots[-1], 10, 'the last replayed frame')
    assert player.proc.returncode == 0
    ac2.stop()
    # every frame replayed, in order: the test's own listener may be matched a moment after the node
    # the player waits for (on a loaded machine, over a second), so it can miss the first frames, never
    # a later one
    assert len(replayed_pots) >= 100, (len(replayed_pots), len(pots))
    assert replayed_pots == pots[len(pots) - len(replayed_pots):]

    # Frame k's output depends on frames 0..k (velocity filter, integrator). A run whose node
    # dropped a frame (descheduled longer than its queue of 10 lasts) differs from there on for a
    # reason that is not the replay: compare up to the first frame either run has no output for.
    # The node got every frame from the start (the player waited for it); the test's listener may have
    # missed the first outputs as it missed the first frames: the comparison starts at its first one.
    for topic in OUTPUTS:
        rec_t, rep_t = recorded[topic], got[topic]
        prefix = []
        heard = [s for s in pots if s in rep_t]
        for s in pots[pots.index(heard[0]):] if heard else []:
            if s not in rec_t or s not in rep_t:
                break
            prefix.append(s)
        assert len(prefix) >= 100, (topic, len(prefix), len(rec_t), len(rep_t))
        for s in prefix:
            a, b = rec_t[s], rep_t[s]
            assert a[0] == b[0]
            for x, y in zip(a[1:], b[1:]):
                np.testing.assert_allclose(x, y, rtol=0, atol=1e-9, err_msg=f'{topic} at stamp {s}')
