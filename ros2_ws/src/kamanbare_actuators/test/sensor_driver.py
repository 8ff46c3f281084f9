"""Test stand-in for the sim's hardware side, for Actuators Control: the latched URDF on
robot_description, one joint_references frame and one switches frame, then potentiometer frames
(16 channels, a slow sine per channel) every 10 ms of stamped time, paced to the wall clock
(--period, default 20 ms: a node descheduled for longer than its queue of 10 frames lasts drops
frames, and its controller state then differs).

References and switches go out once, 0.3 s before the first potentiometer frame: a frame between
potentiometer frames would apply to one frame or the next depending on how the node's executor
takes pending callbacks when it was descheduled (see clock_driver.py).
"""

import argparse
import math
import signal
import time

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from kamanbare_description import urdf_path
from kamanbare_interfaces.msg import SwitchStates

CHANNELS = ('j11', 'j12', 'j13', 'claw1', 'j21', 'j22', 'j23', 'claw2', 'j31', 'j32', 'j33', 'claw3',
            'j41', 'j42', 'j43', 'claw4')
URDF = urdf_path()
T0 = 200_000_000_000


def main():
    p = argparse.ArgumentParser()
    p.add_argument('--frames', type=int, default=300)
    p.add_argument('--wait-subs', type=int, default=1)
    p.add_argument('--period', type=float, default=0.02, help='wall-clock seconds between frames')
    a = p.parse_args()
    stop = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.append(1))
    node = rclpy.create_node('sensor_driver')
    desc = node.create_publisher(String, 'robot_description', QoSProfile(depth=1,
                                                                         durability=DurabilityPolicy.TRANSIENT_LOCAL))
    refs = node.create_publisher(JointState, 'joint_references', 10)
    switches = node.create_publisher(SwitchStates, 'hardware/switches', 10)
    pots = node.create_publisher(JointState, 'hardware/potentiometers', 10)
    desc.publish(String(data=URDF.read_text()))
    deadline = time.monotonic() + 30
    while min(x.get_subscription_count() for x in (refs, switches, pots)) < a.wait_subs \
            and time.monotonic() < deadline and not stop:
        time.sleep(0.02)
    time.sleep(0.3)

    def frame(k, values):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(T0 + k * 10_000_000, 1_000_000_000)
        m.name = list(CHANNELS)
        m.position = [float(v) for v in values]
        return m

    refs.publish(frame(0, [0.2 if not c.startswith('claw') else 0.0 for c in CHANNELS]))
    sw = SwitchStates(name=list(CHANNELS), state=[SwitchStates.OPEN] * len(CHANNELS))
    sw.header.stamp.sec, sw.header.stamp.nanosec = divmod(T0, 1_000_000_000)
    switches.publish(sw)
    time.sleep(0.3)
    print('START', flush=True)
    t_wall = time.perf_counter()
    for k in range(a.frames):
        if stop:
            break
        while time.perf_counter() < t_wall + k * a.period:
            time.sleep(0.0002)
        t = k * 0.01
        pots.publish(frame(k, [0.15 * math.sin(2 * math.pi * 0.7 * t + i) for i in range(16)]))
    print('DONE', flush=True)
    while not stop:
        time.sleep(0.05)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
