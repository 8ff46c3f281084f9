"""Communication node: the base station's TCP link (:mod:`kamanbare_mission.server`) wired to ROS.

Threads: the asyncio event loop (the TCP server) runs in the main thread; rclpy spins a
SingleThreadedExecutor in a second thread. ROS callbacks hand data to the loop only through
``loop.call_soon_threadsafe``; the loop hands the validated mission requests to the executor thread
through a queue that a 5 ms steady-clock timer empties (a guard condition would wake it at once, but
the EventsExecutor of the composed mode does not support them), where
:class:`kamanbare_mission.mission_bridge.MissionBridge` sends them as goals of Mission Control's
actions or calls of its services and turns the answers into protocol replies (JSON exists only on
the TCP side).
The first SIGINT/SIGTERM stops the event loop (rclpy's own signal handlers are not installed), which
closes the server, then shuts rclpy down and joins the spin thread; later signals are ignored.

The shared token comes from the file named by the ``token_file`` parameter (checked: a regular
file of this user, not writable by group or others), else from the environment variable named by
``token_env`` (default KAMANBARE_TOKEN); with neither, a fresh random token is made for this run and
written (mode 0600) to ``<private dir>/token-<port>`` once the port is bound, and removed at
shutdown (:mod:`kamanbare_mission.auth_token`). The token itself is never logged.
"""

from __future__ import annotations

import asyncio
import collections
import pathlib
import sys
import threading

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from kamanbare_common.node import ShutdownSignals, report_bad_start, spin, start_errors
from kamanbare_common.params import declare
from kamanbare_common.qos import LATCHED
from kamanbare_general_control.input_guard import guard_node
from kamanbare_interfaces.msg import InspectionSample, MissionStatus

from . import protocol, status_msg
from .auth_token import TokenError, default_token_path, load_token, new_token, write_token
from .mission_bridge import MissionBridge, sample_dict
from .server import CommServer, ServerConfig

REQUEST_POLL_S = 0.005      # how often the executor thread takes the requests queued by the event loop


class Communication(Node):
    def __init__(self):
        super().__init__('communication')
        self.guard = guard_node(self)     # inputs rejected are counted; a callback error never ends the node
        p = lambda *a, **k: declare(self, *a, **k)
        self.config = ServerConfig(
            host=p('host', '127.0.0.1', 'address the TCP server binds (0.0.0.0 exposes it to the network)'),
            port=p('port', 7800, 'TCP port (0 = any free port; see port_file)', 0, 65535),
            max_clients=p('max_clients', 8, 'connections beyond this are refused', 1, 1000),
            max_auth_failures=p('max_auth_failures', 3, 'failed authentications before the connection closes',
                                1, 100),
            auth_timeout_s=p('auth_timeout_s', 10.0, 'a connection must authenticate within this [s]', 0.1, 3600.0),
            idle_timeout_s=p('idle_timeout_s', 60.0, 'an authenticated connection silent this long closes [s]',
                             0.1, 86400.0),
            mission_timeout_s=p('mission_timeout_s', 2.0, 'Mission Control must answer within this [s]', 0.05, 60.0),
            write_timeout_s=p('write_timeout_s', 5.0, 'a client not reading its replies this long closes [s]',
                              0.1, 600.0),
            max_buffer_bytes=p('max_buffer_bytes', 1 << 20, 'per-client output backlog limit [bytes]',
                               4096, 1 << 30),
            max_inflight=p('max_inflight', 64, 'mission requests pending per client', 1, 10000),
            inspections_kept=p('inspections_kept', 1000, 'inspection samples kept for the inspections command',
                               1, 1000000),
            max_unauthenticated=p('max_unauthenticated', 8, 'connections waiting for auth (the oldest is dropped)',
                                  1, 1000),
            max_unauthenticated_per_source=p('max_unauthenticated_per_source', 4,
                                             'connections waiting for auth from one address', 1, 1000),
            auth_backoff_s=p('auth_backoff_s', 0.1, 'wait after the first wrong token from an address, doubling [s]',
                             0.0, 60.0),
            auth_backoff_max_s=p('auth_backoff_max_s', 2.0, 'longest wait before a token check [s]', 0.0, 600.0),
            auth_global_rate=p('auth_global_rate', 10.0, 'token checks per second in total while guessing [1/s]',
                               0.1, 10000.0),
            auth_forget_s=p('auth_forget_s', 60.0, "an address's wrong tokens are forgotten after this [s]",
                            1.0, 86400.0),
            max_total_buffer_bytes=p('max_total_buffer_bytes', 16 << 20, 'output backlog of all clients [bytes]',
                                     65536, 1 << 31),
            close_grace_s=p('close_grace_s', 1.0, 'a closing client not reading is then cut off [s]', 0.01, 60.0))
        self.port_file = p('port_file', '', 'if set, the bound port is written to this file')
        self.token = load_token(p('token_file', '', 'file holding the shared token'),
                                p('token_env', 'KAMANBARE_TOKEN', 'environment variable holding the token'),
                                self.get_logger())
        self.token_path: pathlib.Path | None = None        # this run's generated token file
        self._token_generated = self.token is None
        if self.token is None:
            self.token = new_token()
        self.loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._stop_requested = False
        self.server: CommServer | None = None
        self.bridge = MissionBridge(self, self._answer, self._push)
        self._requests = collections.deque()       # from the event loop to the executor thread
        self.create_timer(REQUEST_POLL_S, self._take_requests, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_subscription(MissionStatus, 'mission/status', self._on_status, LATCHED)
        self.create_subscription(InspectionSample, 'mission/inspection', self._on_sample, 50)

    def _on_status(self, msg):
        """Mission Control's typed status, as the protocol's telemetry object, to the event loop."""
        loop, server = self.loop, self.server
        if loop is not None and server is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(server.on_status_record, status_msg.to_dict(msg))
            except RuntimeError:       # the loop closed meanwhile (shutdown)
                pass

    def _on_sample(self, msg):
        """A typed inspection sample, as the protocol's record, to the event loop."""
        loop, server = self.loop, self.server
        if loop is not None and server is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(server.on_inspection_record, sample_dict(msg))
            except RuntimeError:       # the loop closed meanwhile (shutdown)
                pass

    def send_to_mission(self, lines: list):
        """The server's validated mission requests (called in the event loop): to the executor thread."""
        self._requests.extend(lines)

    def _take_requests(self):
        while self._requests:
            for req in protocol.parse_batch(self._requests.popleft()):
                if isinstance(req, protocol.ProtocolError):      # not possible from the server: say so
                    self._answer(protocol.reply_object(req.id, error=(protocol.INTERNAL, req.message)))
                else:
                    self.bridge.request(req.id, req.command, req.args)

    def _answer(self, reply: dict):
        loop, server = self.loop, self.server
        if loop is not None and server is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(server.on_reply_object, reply)
            except RuntimeError:       # the loop closed meanwhile (shutdown)
                pass

    def _push(self, stream: str, data: dict):
        loop, server = self.loop, self.server
        if loop is not None and server is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(server.push_stream, stream, data)
            except RuntimeError:
                pass

    def mission_available(self) -> bool:
        return self.bridge.available()

    def stop(self):
        """End :meth:`serve`, also before it started (from a signal handler or another thread)."""
        self._stop_requested = True
        loop, event = self.loop, self._stop
        if loop is not None and event is not None and not loop.is_closed():
            loop.call_soon_threadsafe(event.set)

    async def serve(self):
        self._stop = stop = asyncio.Event()
        self.loop = asyncio.get_running_loop()
        if self._stop_requested:
            stop.set()
        self.server = CommServer(self.config, self.token, self.send_to_mission, self.mission_available,
                                 log=_LoggerAdapter(self.get_logger()))
        port = await self.server.start()
        if self.token_path is None and self._token_generated:
            self.token_path = write_token(default_token_path(port), self.token)
            self.get_logger().info(f'no token configured: this run\'s token is in {self.token_path} (mode 0600)')
        if self.port_file:
            tmp = pathlib.Path(self.port_file + '.tmp')
            tmp.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(f'{port}\n')
            tmp.replace(self.port_file)
        self.get_logger().info(f'listening on {self.config.host}:{port} (NDJSON, token required)')
        await stop.wait()
        self.get_logger().info('shutting down')
        await self.server.close()
        if self.token_path is not None:
            try:
                self.token_path.unlink()
            except OSError:
                pass


class _LoggerAdapter:
    def __init__(self, logger):
        self._l = logger

    def info(self, msg):
        self._l.info(msg)

    def warning(self, msg):
        self._l.warning(msg)

    def error(self, msg):
        self._l.error(msg)


def main(args=None):
    # Two busy threads share the GIL: with the default 5 ms switch interval, every hand-over from the
    # event loop to the rclpy thread can wait 5 ms (a convoy), which capped the round trips to
    # Mission Control at a few hundred per second. 0.5 ms keeps both threads responsive.
    sys.setswitchinterval(0.0005)
    # SIGINT/SIGTERM: the first stops the event loop (Communication.stop), later ones are ignored
    # (a Ctrl-C to the process group under ros2 launch delivers SIGINT twice)
    stop_requested = []
    signals = ShutdownSignals(on_first=lambda: stop_requested.append(True)).install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Communication()
    except start_errors((OSError, TokenError)) as e:
        signals.stopping()
        rclpy.try_shutdown()
        return report_bad_start('communication', e)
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
        node.destroy_node()
    return code
