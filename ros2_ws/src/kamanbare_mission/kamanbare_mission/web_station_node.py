"""web_station node: the browser base station (:mod:`kamanbare_mission.web_station`) wired to ROS.

The asyncio loop (HTTP + WebSocket) runs in the main thread; rclpy spins the node (its parameter
services) in a second thread. The topics the page shows are not handled per message: a second
node that no executor spins holds the subscriptions, and before every live frame the loop takes
what has queued on them (every ``cpg/output`` and ``joint_references`` sample, the latest of the
others), so a 200 Hz topic costs no executor wake-up per message.
Authentication and commands go through the Communication node's TCP link (PROTOCOL.md); this node
holds no token.
"""

from __future__ import annotations

import asyncio
import pathlib
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from kamanbare_common.node import ShutdownSignals, report_bad_start, spin, start_errors
from kamanbare_common.params import declare
from kamanbare_common.qos import latest, reliable, sensor_data
from kamanbare_interfaces.msg import ClawStates, CpgState

from .web_station import WebConfig, WebStation


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


class WebStationNode(Node):
    def __init__(self):
        super().__init__('web_station')
        p = lambda *a, **k: declare(self, *a, **k)
        self.config = WebConfig(
            host=p('host', '127.0.0.1', 'address the page and WebSocket bind (0.0.0.0 exposes them to the network)'),
            port=p('port', 8780, 'HTTP/WebSocket port (0 = any free port; see port_file)', 0, 65535),
            comm_host=p('comm_host', '127.0.0.1', "the Communication node's TCP address"),
            comm_port=p('comm_port', 7800, "the Communication node's TCP port (0: read comm_port_file)", 0, 65535),
            comm_port_file=p('comm_port_file', '', 'file the Communication node writes its port to'),
            max_clients=p('max_clients', 8, 'authenticated browsers at once', 1, 1000),
            max_pending=p('max_pending', 8, 'browsers waiting to authenticate (the oldest gives way)', 1, 1000),
            max_frame_bytes=p('max_frame_bytes', 16384, 'largest browser message [bytes]', 256, 1 << 20),
            max_auth_failures=p('max_auth_failures', 3, 'failed attempts before a browser is closed', 1, 100),
            auth_timeout_s=p('auth_timeout_s', 10.0, 'a browser must authenticate within this [s]', 0.1, 3600.0),
            push_rate_hz=p('push_rate_hz', 10.0, 'live frames per second', 0.5, 100.0),
            max_buffer_bytes=p('max_buffer_bytes', 1 << 20, 'output queued per browser [bytes]', 4096, 1 << 30),
            write_timeout_s=p('write_timeout_s', 5.0, 'a browser not reading this long is cut off [s]', 0.1, 600.0),
            comm_timeout_s=p('comm_timeout_s', 5.0, 'connecting and authenticating at Communication [s]', 0.1, 60.0),
            ping_interval_s=p('ping_interval_s', 20.0, 'ping on the TCP link (Communication idles out at 60 s) [s]',
                              0.1, 3600.0),
            diagnostics_kept=p('diagnostics_kept', 50, 'WARN/ERROR diagnostics kept for new browsers', 1, 10000))
        self.port_file = p('port_file', '', 'if set, the bound port is written to this file')
        self.station: WebStation | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._stop_requested = False
        # sampled topics: a node no executor spins; drain() takes from them in the event loop
        self.probe = rclpy.create_node('web_station_probe', namespace=self.get_namespace(), context=self.context,
                                       start_parameter_services=False)
        every = sensor_data(400)
        last = latest()
        nothing = lambda _m: None  # noqa: E731 - never called: the probe node is not spun
        self.subs = {
            'cpg': self.probe.create_subscription(CpgState, 'cpg/output', nothing, every),
            'refs': self.probe.create_subscription(JointState, 'joint_references', nothing,
                                                   sensor_data(1000)),
            'joints': self.probe.create_subscription(JointState, 'joint_states', nothing, last),
            'odom': self.probe.create_subscription(Odometry, 'ground_truth/odom', nothing, last),
            'claws': self.probe.create_subscription(ClawStates, 'ground_truth/claws', nothing, last),
            'diag': self.probe.create_subscription(DiagnosticArray, '/diagnostics', nothing, reliable(200)),
        }

    @staticmethod
    def _take_all(sub, limit: int):
        out = []
        with sub.handle:
            for _ in range(limit):
                got = sub.handle.take_message(sub.msg_type, False)
                if got is None:
                    break
                out.append(got[0])
        return out

    def drain(self):
        live = self.station.live
        for m in self._take_all(self.subs['diag'], 500):
            t = _stamp(m)
            for s in m.status:
                level = s.level[0] if isinstance(s.level, bytes) else int(s.level)
                live.add_diagnostic(level, s.name, s.message, t)
        if not any(b.authed for b in self.station.browsers):
            return          # nobody watching: the keep-last queues drop what is not taken
        for m in self._take_all(self.subs['cpg'], 2000):
            live.add_cpg(_stamp(m), m.leg, m.output)
        for m in self._take_all(self.subs['refs'], 5000):
            live.add_refs(_stamp(m), m.name, m.position)
        for key in ('joints', 'claws', 'odom'):
            got = self._take_all(self.subs[key], 50)
            if not got:
                continue
            m = got[-1]
            if key == 'joints':
                live.set_claws(m.name, m.position)
            elif key == 'claws':
                live.set_claw_truth([c.name for c in m.claws], [c.grip for c in m.claws])
            else:
                q = m.pose.pose.position
                live.set_truth(_stamp(m), q.x, q.y, q.z)

    def stop(self):
        self._stop_requested = True
        loop, event = self.loop, self._stop
        if loop is not None and event is not None and not loop.is_closed():
            loop.call_soon_threadsafe(event.set)

    async def serve(self):
        self._stop = stop = asyncio.Event()
        self.loop = asyncio.get_running_loop()
        if self._stop_requested:
            stop.set()
        self.station = WebStation(self.config, log=self.get_logger())
        self.station.before_push = self.drain
        await self.station.start()
        if self.port_file:
            tmp = pathlib.Path(self.port_file + '.tmp')
            tmp.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(f'{self.station.port}\n')
            tmp.replace(self.port_file)
        self.get_logger().info(f'serving {self.station.url()} (the page asks for the Communication token)')
        await stop.wait()
        self.get_logger().info('shutting down')
        await self.station.close()


def main(args=None):
    sys.setswitchinterval(0.0005)       # as in communication: two threads share the GIL
    stop_requested = []
    signals = ShutdownSignals(on_first=lambda: stop_requested.append(True)).install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = WebStationNode()
    except start_errors((OSError,)) as e:
        signals.stopping()
        rclpy.try_shutdown()
        return report_bad_start('web_station', e)
    signals.on_first = node.stop
    if stop_requested:
        node.stop()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread = threading.Thread(target=spin, args=(node, executor, signals), name='rclpy-spin', daemon=True)
    thread.start()
    code = 0
    try:
        asyncio.run(node.serve())
    except KeyboardInterrupt:
        pass
    except (OSError, ValueError) as e:
        node.get_logger().error(f'cannot serve: {e}')
        code = 2
    finally:
        signals.stopping()
        rclpy.try_shutdown()
        thread.join(timeout=5.0)
        executor.shutdown(timeout_sec=1.0)
        node.probe.destroy_node()
        node.destroy_node()
    return code
