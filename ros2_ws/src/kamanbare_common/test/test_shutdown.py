"""kamanbare_common.node.spin: a shutdown racing a busy executor ends cleanly; a real error still surfaces."""

import threading

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from kamanbare_common.node import spin


def busy(callback=None):
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('busy_probe', context=ctx)
    pub = node.create_publisher(String, 'busy', 10)
    node.create_subscription(String, 'busy', lambda m: None, 10)
    node.create_timer(0.0005, callback or (lambda: pub.publish(String(data='x' * 100))))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    return ctx, node, ex


def test_shutdown_during_busy_spin_is_clean():
    for _ in range(8):
        ctx, node, ex = busy()
        threading.Timer(0.15, ctx.try_shutdown).start()
        spin(node, ex)                       # must return, not raise
        assert not ctx.ok()
        node.destroy_node()


def test_runtime_error_while_running_is_raised():
    def boom():
        raise RuntimeError('a real bug')
    ctx, node, ex = busy(boom)
    with pytest.raises(RuntimeError, match='a real bug'):
        spin(node, ex)
    node.destroy_node()
    ctx.try_shutdown()
