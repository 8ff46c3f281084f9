"""Communication node: the base station's TCP link (:mod:`kamanbare_mission.server`) wired to ROS.

Threads: the asyncio event loop (the TCP server) runs in the main thread; rclpy spins a
SingleThreadedExecutor in a second thread. ROS callbacks hand data to the loop only through
``loop.call_soon_threadsafe``; the loop publishes the validated commands on ``mission/command``.
The first SIGINT/SIGTERM stops the event loop (rclpy's own signal handlers are not installed), which
closes the server, then shuts rclpy down and joins the spin thread; later signals are ignored.

The shared token comes from the file named by the ``token_file`` parameter, else from the
environment variable named by ``token_env`` (default KAMANBARE_TOKEN); with neither, a random token
is generated and written (mode 0600) to ``$XDG_RUNTIME_DIR/kamanbare/token`` or
``/tmp/kamanbare-<uid>/token``. The token itself is never logged.
"""

from __future__ import annotations

import asyncio
import os
import pathlib
import secrets
import sys
import threading

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from .ros_util import LATCHED, ShutdownSignals, declare, spin
from .server import CommServer, ServerConfig


def default_token_path() -> pathlib.Path:
    if os.environ.get('XDG_RUNTIME_DIR'):
        return pathlib.Path(os.environ['XDG_RUNTIME_DIR']) / 'kamanbare' / 'token'
    return pathlib.Path(f'/tmp/kamanbare-{os.getuid()}') / 'token'


def load_token(token_file: str, token_env: str, log) -> str:
    if token_file:
        token = pathlib.Path(token_file).read_text().strip()
        log.info(f'token read from {token_file}')
        return token
    if os.environ.get(token_env):
        log.info(f'token read from ${token_env}')
        return os.environ[token_env].strip()
    path = default_token_path()
    if path.exists():
        log.info(f'token read from {path}')
        return path.read_text().strip()
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    token = secrets.token_urlsafe(24)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, 'w') as fh:
        fh.write(token + '\n')
    log.info(f'no token configured: generated one in {path} (mode 0600)')
    return token


class Communication(Node):
    def __init__(self):
        super().__init__('communication')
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
                               1, 1000000))
        self.port_file = p('port_file', '', 'if set, the bound port is written to this file')
        self.token = load_token(p('token_file', '', 'file holding the shared token'),
                                p('token_env', 'KAMANBARE_TOKEN', 'environment variable holding the token'),
                                self.get_logger())
        self.loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._stop_requested = False
        self.server: CommServer | None = None
        self.pub_command = self.create_publisher(String, 'mission/command', QoSProfile(depth=1000))
        self.create_subscription(String, 'mission/reply', lambda m: self._to_loop('on_reply', m.data),
                                 QoSProfile(depth=1000))
        self.create_subscription(String, 'mission/status', lambda m: self._to_loop('on_status', m.data), LATCHED)
        self.create_subscription(String, 'mission/inspection', lambda m: self._to_loop('on_inspection', m.data), 50)

    def _to_loop(self, method: str, data: str):
        loop, server = self.loop, self.server
        if loop is not None and server is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(getattr(server, method), data)
            except RuntimeError:       # the loop closed meanwhile (shutdown)
                pass

    def send_to_mission(self, lines: list):
        """One request as an object, several as a JSON array (Mission Control accepts both)."""
        data = lines[0] if len(lines) == 1 else b'[' + b','.join(lines) + b']'
        self.pub_command.publish(String(data=data.decode()))

    def mission_available(self) -> bool:
        return self.pub_command.get_subscription_count() > 0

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
        if self.port_file:
            tmp = pathlib.Path(self.port_file + '.tmp')
            tmp.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(f'{port}\n')
            tmp.replace(self.port_file)
        self.get_logger().info(f'listening on {self.config.host}:{port} (NDJSON, token required)')
        await stop.wait()
        self.get_logger().info('shutting down')
        await self.server.close()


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
    except (OSError, ValueError) as e:
        signals.stopping()
        print(f'communication: {e}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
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
