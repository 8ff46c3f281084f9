"""Test stand-in for the sim's time master: /clock in fixed steps paced to the wall clock, and one
cmd_vel 0.3 s before the first tick.

A cmd_vel *between* ticks would make the run depend on the order in which the node's executor
takes a pending /clock update and a pending cmd_vel when it was descheduled (subscription order,
not arrival order): on a loaded machine two runs of the same node then differ by a tick in when
the command applies. Before the first tick its place is unambiguous.

    python clock_driver.py --ticks N --step 0.005 --wait-subs 2
"""

import argparse
import signal
import time

from geometry_msgs.msg import Twist
import rclpy
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

T0 = 100.0
CMD = (0.08, 0.3)  # linear.x, angular.z


def main():
    p = argparse.ArgumentParser()
    p.add_argument('--ticks', type=int, default=400)
    p.add_argument('--step', type=float, default=0.005)
    p.add_argument('--wait-subs', type=int, default=1)
    a = p.parse_args()
    stop = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.append(1))
    node = rclpy.create_node('clock_driver')
    clock = node.create_publisher(Clock, '/clock', QoSProfile(depth=10))
    cmd = node.create_publisher(Twist, 'cmd_vel', QoSProfile(depth=10))
    deadline = time.monotonic() + 30
    while (clock.get_subscription_count() < a.wait_subs or cmd.get_subscription_count() < a.wait_subs) \
            and time.monotonic() < deadline and not stop:
        time.sleep(0.02)
    time.sleep(0.2)
    tw = Twist()
    tw.linear.x, tw.angular.z = CMD
    cmd.publish(tw)
    time.sleep(0.3)
    print('START', flush=True)
    t_wall = time.perf_counter()
    for k in range(a.ticks):
        if stop:
            break
        target = t_wall + k * a.step
        while time.perf_counter() < target:
            time.sleep(0.0002)
        msg = Clock()
        ns = int(round((T0 + k * a.step) * 1e9))
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        clock.publish(msg)
    print('DONE', flush=True)
    while not stop:
        time.sleep(0.05)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
