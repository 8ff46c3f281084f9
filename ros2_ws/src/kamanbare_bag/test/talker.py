"""Test publisher: JointState messages with a counter, optionally a latched String and a late topic.

    python talker.py --count N --rate HZ [--wait-sub S] [--latched] [--late-topic NAME --late-after S]

Message i of ``js`` has position[0] = i, header.stamp = (i, i), name j0..j15 (16 channels, the size of
the robot's joint messages). Publishes pre-serialized bytes (rosbags' CDR serializer) when
--serialized is given, the fastest path for floods. Prints 'PUBLISHED <topic> <n>' per topic when done,
then stays alive until SIGINT/SIGTERM.
"""

import argparse
import signal
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String

NAMES = [f'j{i}' for i in range(16)]


def joint_state(i: int) -> JointState:
    m = JointState()
    m.header.stamp.sec = i
    m.header.stamp.nanosec = i
    m.header.frame_id = 'base_link'
    m.name = NAMES
    m.position = [float(i)] + [0.5] * 15
    m.velocity = [1.0] * 16
    m.effort = [-0.25] * 16
    return m


def serialized_joint_states(n: int) -> list:
    """CDR bytes as the wire carries them (rclpy 7.1.6 serialize_message appends junk bytes)."""
    import numpy as np
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    JS, H, T = (ts.types[t] for t in ('sensor_msgs/msg/JointState', 'std_msgs/msg/Header',
                                       'builtin_interfaces/msg/Time'))
    out = []
    for i in range(n):
        m = JS(header=H(stamp=T(sec=i, nanosec=i), frame_id='base_link'), name=NAMES,
               position=np.array([float(i)] + [0.5] * 15), velocity=np.ones(16), effort=np.full(16, -0.25))
        out.append(bytes(ts.serialize_cdr(m, 'sensor_msgs/msg/JointState')))
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument('--count', type=int, default=100)
    p.add_argument('--rate', type=float, default=100.0, help='0 = as fast as possible')
    p.add_argument('--topic', default='js')
    p.add_argument('--depth', type=int, default=10)
    p.add_argument('--best-effort', action='store_true')
    p.add_argument('--wait-sub', type=float, default=10.0, help='wait up to S s for a subscriber first')
    p.add_argument('--latched', action='store_true', help='also publish a transient-local String on status')
    p.add_argument('--late-topic', default='')
    p.add_argument('--late-after', type=float, default=1.0)
    p.add_argument('--serialized', action='store_true')
    p.add_argument('--start-after', type=float, default=0.0)
    a = p.parse_args()
    stop = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.append(1))
    node = rclpy.create_node('talker')
    qos = QoSProfile(depth=a.depth, reliability=ReliabilityPolicy.BEST_EFFORT if a.best_effort
                     else ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointState, a.topic, qos)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    if a.latched:
        lp = node.create_publisher(String, 'status', QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        lp.publish(String(data='latched hello'))
        print('PUBLISHED /status 1', flush=True)
    data = serialized_joint_states(a.count) if a.serialized else None
    t_end = time.monotonic() + a.wait_sub
    while pub.get_subscription_count() == 0 and time.monotonic() < t_end and not stop:
        time.sleep(0.01)
    time.sleep(a.start_after)
    print('START', flush=True)
    t0 = time.perf_counter()
    late = None
    n = 0
    while n < a.count and not stop:
        if a.rate > 0:
            target = t0 + n / a.rate
            while True:
                d = target - time.perf_counter()
                if d <= 0:
                    break
                if d > 0.001:
                    time.sleep(d - 0.0008)
        pub.publish(data[n] if data is not None else joint_state(n))
        n += 1
        if a.late_topic and late is None and time.perf_counter() - t0 >= a.late_after:
            late = node.create_publisher(String, a.late_topic, 10)
    dt = time.perf_counter() - t0
    print(f'PUBLISHED /{a.topic} {n} in {dt:.3f} s', flush=True)
    if a.late_topic:
        if late is None:
            late = node.create_publisher(String, a.late_topic, 10)
        t_end = time.monotonic() + a.wait_sub
        while late.get_subscription_count() == 0 and time.monotonic() < t_end and not stop:
            time.sleep(0.01)
        for i in range(5):
            late.publish(String(data=f'late {i}'))
        print(f'PUBLISHED /{a.late_topic} 5', flush=True)
    while not stop:
        ex.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
