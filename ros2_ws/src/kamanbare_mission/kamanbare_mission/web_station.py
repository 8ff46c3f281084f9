"""The browser base station: a page and a WebSocket, served from the robot side, without ROS.

One port serves the page's three files (``web/index.html``, ``app.js``, ``style.css`` in this
package, nothing else) and the WebSocket ``/ws``. The browser's first WebSocket message must be
the protocol's ``auth`` request with the token the user typed in; the token never appears in a URL.

**No second way in.** The station holds no token and checks none itself: for every browser
connection it opens a TCP connection to the Communication server (PROTOCOL.md) and forwards the
browser's ``auth`` there, so the token, its back-off and the client limits are the TCP link's. Every
command the browser sends is parsed with :func:`kamanbare_mission.protocol.parse_request` and then
sent over that same TCP connection, where Communication validates it again and forwards it to
Mission Control; replies and refusals come back to the page with the browser's own id. Live data
(the telemetry and inspection streams of that TCP connection, and the station's own ``live`` and
``diagnostics`` frames built from ROS topics by the node) goes only to authenticated browsers.

Limits: ``max_frame_bytes`` per browser message (bigger frames close the connection with 1009,
by the websockets library), ``max_clients`` authenticated browsers and ``max_pending`` waiting for
``auth`` (the oldest waiting one gives way), ``max_auth_failures`` per connection, ``auth_timeout_s``.
Output per browser is a queue bounded by ``max_buffer_bytes``: while it is over, stream frames for
that browser are dropped (never replies); a browser over it for ``write_timeout_s`` or over four
times it is cut off (transport aborted, so its buffers are freed at once).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
from dataclasses import dataclass
import itertools
import json
import logging
import math
import pathlib
import time

from websockets.asyncio.server import serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Response

from kamanbare_description.names import CLAWS, LEGS

from . import protocol as p

WEB_DIR = pathlib.Path(__file__).resolve().parent / 'web'
ASSETS = {'/': ('index.html', 'text/html; charset=utf-8'),
          '/index.html': ('index.html', 'text/html; charset=utf-8'),
          '/app.js': ('app.js', 'text/javascript; charset=utf-8'),
          '/style.css': ('style.css', 'text/css; charset=utf-8')}
# the browser may not send subscribe/unsubscribe: the station manages the streams of its TCP link
BROWSER_COMMANDS = tuple(n for n in p.COMMANDS if n not in ('subscribe', 'unsubscribe'))
SECURITY_HEADERS = [
    ('Content-Security-Policy', "default-src 'self'; connect-src 'self'; img-src 'self' data:; "
                                "frame-ancestors 'none'; base-uri 'none'; form-action 'none'"),
    ('X-Content-Type-Options', 'nosniff'),
    ('Referrer-Policy', 'no-referrer'),
    ('Cache-Control', 'no-store'),
]
STANCE_CLAW_MAX = 0.05      # a claw reference at or below this [rad] is closed: stance (as the report's gait.png)


@dataclass
class WebConfig:
    host: str = '127.0.0.1'
    port: int = 8780
    comm_host: str = '127.0.0.1'
    comm_port: int = 7800               # 0: read it from comm_port_file at each connection
    comm_port_file: str = ''
    max_clients: int = 8                # authenticated browsers
    max_pending: int = 8                # browsers waiting for auth (the oldest gives way)
    max_frame_bytes: int = 16384        # one browser message (auth or a command)
    max_auth_failures: int = 3
    auth_timeout_s: float = 10.0
    push_rate_hz: float = 10.0          # live frames per second
    max_buffer_bytes: int = 1 << 20     # output queued for one browser
    write_timeout_s: float = 5.0
    comm_timeout_s: float = 5.0         # connect and auth at Communication
    ping_interval_s: float = 20.0       # keeps the TCP link inside Communication's idle timeout
    diagnostics_kept: int = 50


class LiveData:
    """What the ROS side saw since the last frame, turned into one JSON-ready ``live`` frame.

    ``add_cpg``/``add_refs`` take every sample (the node drains its subscriptions), the rest keep
    their latest value. Memory is bounded: at most ``max_samples`` samples wait for a frame.
    """

    def __init__(self, max_samples: int = 2000, diagnostics_kept: int = 50):
        self.cpg = collections.deque(maxlen=max_samples)        # (t, h1..h4)
        self.gait = collections.deque(maxlen=max_samples)       # (t, stance bits) on change
        self._stance = None
        self.claw_pos: dict = {}
        self.claw_truth: dict = {}
        self.truth_z0 = None
        self.truth = None
        self.t = None
        self.diagnostics = collections.deque(maxlen=diagnostics_kept)   # WARN/ERROR/STALE, newest last
        self.new_diagnostics: list = []
        self._diag_last: dict = {}

    def add_cpg(self, t: float, names, values):
        by = dict(zip(names, values))
        self.cpg.append([round(t, 4)] + [_num(by.get(leg)) for leg in LEGS])
        self.t = t

    def add_refs(self, t: float, names, positions):
        by = dict(zip(names, positions))
        bits = 0
        for k, claw in enumerate(CLAWS):
            v = by.get(claw)
            if v is not None and v <= STANCE_CLAW_MAX:
                bits |= 1 << k
        if bits != self._stance:
            self._stance = bits
            self.gait.append([round(t, 4), bits])
        self.t = t

    def set_claws(self, names, positions):
        for n, v in zip(names, positions):
            if n in CLAWS:
                self.claw_pos[n] = _num(v)

    def set_claw_truth(self, names, states):
        self.claw_truth = {n: _num(v) for n, v in zip(names, states)}

    def set_truth(self, t: float, x: float, y: float, z: float):
        if self.truth_z0 is None:
            self.truth_z0 = (x, y, z)
        x0, y0, z0 = self.truth_z0
        self.truth = {'t': round(t, 3), 'height_m': _num(z - z0), 'moved_m': _num(math.hypot(x - x0, y - y0))}

    def add_diagnostic(self, level: int, name: str, message: str, t: float):
        """Keep WARN (1), ERROR (2) and STALE (3) entries; an unchanged repeat only counts."""
        if level < 1:
            self._diag_last.pop(name, None)
            return
        key = (name, level, message)
        if self._diag_last.get(name) == key:
            return
        self._diag_last[name] = key
        entry = {'t': round(t, 3), 'level': ('WARN', 'ERROR', 'STALE')[min(level, 3) - 1],
                 'name': name[:200], 'message': message[:500]}
        self.diagnostics.append(entry)
        self.new_diagnostics.append(entry)
        del self.new_diagnostics[:-self.diagnostics.maxlen]

    def frame(self) -> dict | None:
        """The frame since the last call (None when nothing arrived), and start a new one."""
        if not self.cpg and not self.gait and self.t is None and self.truth is None and not self.claw_pos:
            return None
        claws = {}
        for k, name in enumerate(CLAWS):
            claws[name] = {'angle': self.claw_pos.get(name), 'truth': self.claw_truth.get(name),
                           'stance': None if self._stance is None else bool(self._stance & (1 << k))}
        out = {'t': None if self.t is None else round(self.t, 4), 'cpg': list(self.cpg), 'gait': list(self.gait),
               'claws': claws, 'truth': self.truth}
        self.cpg.clear()
        self.gait.clear()
        return out

    def take_diagnostics(self) -> list:
        out, self.new_diagnostics = self.new_diagnostics, []
        return out


def _num(v):
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return round(f, 5) if math.isfinite(f) else None


def _text(obj) -> str:
    return json.dumps(p.sanitize(obj), separators=(',', ':'), allow_nan=False)


class Browser:
    """One WebSocket connection: its bounded output queue, its TCP link to Communication."""

    def __init__(self, station: WebStation, ws):
        self.station, self.ws = station, ws
        addr = ws.remote_address
        self.peer = f'{addr[0]}:{addr[1]}' if isinstance(addr, tuple) else str(addr)
        self.authed = False
        self.failures = 0
        self.connected = time.monotonic()
        self.queue: collections.deque = collections.deque()
        self.queued = 0
        self.wake = asyncio.Event()
        self.over_since: float | None = None
        self.dropped = 0
        self.closed = False
        self.reader = self.writer = None
        self.ids = itertools.count(1)
        self.pending: dict = {}          # TCP id -> browser id (None: the station's own request)
        self.tasks: set = set()

    def put(self, text: str, droppable: bool = True):
        """Queue one frame; stream frames are dropped while this browser's queue is over its limit."""
        if self.closed:
            return
        cfg = self.station.config
        size = len(text)
        now = time.monotonic()
        if self.queued > cfg.max_buffer_bytes:
            if self.over_since is None:
                self.over_since = now
            if self.queued > 4 * cfg.max_buffer_bytes or now - self.over_since > cfg.write_timeout_s:
                self.station.stats['slow_dropped'] += 1
                self.station.log.warning(f'{self.peer}: not reading (queued {self.queued} bytes), cut off')
                self.abort()
                return
            if droppable:
                self.dropped += 1
                self.station.stats['frames_dropped'] += 1
                return
        else:
            self.over_since = None
        self.queue.append(text)
        self.queued += size
        self.wake.set()

    async def sender(self):
        try:
            while not self.closed or self.queue:
                await self.wake.wait()
                self.wake.clear()
                while self.queue:
                    text = self.queue.popleft()
                    self.queued -= len(text)
                    await self.ws.send(text)
        except ConnectionClosed:
            pass

    def abort(self):
        """Cut the connection now: the socket and every buffer of it are freed."""
        self.close_link()
        if not self.closed:
            self.closed = True
            self.queue.clear()
            self.queued = 0
            self.wake.set()
        with contextlib.suppress(Exception):
            self.ws.transport.abort()

    def close_link(self):
        if self.writer is not None:
            with contextlib.suppress(Exception):
                self.writer.transport.abort()
            self.writer = None


class WebStation:
    def __init__(self, config: WebConfig, log=None, web_dir: pathlib.Path = WEB_DIR):
        self.config = config
        self.log = log or logging.getLogger('web_station')
        self.web_dir = web_dir
        self.assets = {}
        for path, (name, ctype) in ASSETS.items():
            data = (web_dir / name).read_bytes()       # read once: a missing asset fails at start, clearly
            self.assets[path] = (data, ctype)
        self.live = LiveData(diagnostics_kept=config.diagnostics_kept)
        self.browsers: set[Browser] = set()
        self.stats = collections.Counter()
        self.server = None
        self.port = None
        self._push_task = None
        self.last_status: str | None = None
        self.before_push = None             # called before each live frame (the node drains its topics there)

    # ---- life cycle ------------------------------------------------------------------------
    async def start(self) -> int:
        cfg = self.config
        self.server = await serve(
            self._handle, cfg.host, cfg.port, process_request=self._http,
            max_size=cfg.max_frame_bytes, max_queue=4, write_limit=65536, compression=None,
            open_timeout=10, ping_interval=20, ping_timeout=20, close_timeout=1,
            server_header='kamanbare-web-station', logger=logging.getLogger('kamanbare.web_station.ws'))
        self.port = self.server.sockets[0].getsockname()[1] if hasattr(self.server, 'sockets') else cfg.port
        self._push_task = asyncio.ensure_future(self._pusher())
        return self.port

    async def close(self):
        if self._push_task is not None:
            self._push_task.cancel()
        for b in list(self.browsers):
            b.abort()
        if self.server is not None:
            self.server.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.server.wait_closed(), 2.0)

    def url(self) -> str:
        host = self.config.host if self.config.host not in ('0.0.0.0', '::', '') else '127.0.0.1'
        return f'http://{host}:{self.port}/'

    # ---- HTTP: the three files, the WebSocket upgrade --------------------------------------
    def _http(self, connection, request):
        path = request.path.split('?', 1)[0]
        if path == '/ws':
            origin = request.headers.get('Origin')
            host = request.headers.get('Host')
            if origin is not None and origin not in (f'http://{host}', f'https://{host}'):
                self.stats['bad_origin'] += 1
                return self._response(403, b'cross-origin WebSocket refused\n', 'text/plain; charset=utf-8')
            return None                     # the WebSocket handshake goes on
        asset = self.assets.get(path)
        if asset is None:
            return self._response(404, b'not found\n', 'text/plain; charset=utf-8')
        return self._response(200, asset[0], asset[1])

    @staticmethod
    def _response(status: int, body: bytes, ctype: str) -> Response:
        reason = {200: 'OK', 403: 'Forbidden', 404: 'Not Found'}[status]
        headers = Headers([('Content-Type', ctype), ('Content-Length', str(len(body))), ('Connection', 'close')]
                          + SECURITY_HEADERS)
        return Response(status, reason, headers, body)

    # ---- one browser -----------------------------------------------------------------------
    async def _handle(self, ws):
        b = Browser(self, ws)
        cfg = self.config
        self.stats['connections'] += 1
        if sum(1 for x in self.browsers if x.authed) >= cfg.max_clients:
            self.stats['refused_full'] += 1
            with contextlib.suppress(Exception):
                await ws.send(_text(p.reply_object(None, error=(p.TOO_MANY_CLIENTS,
                                                                f'at most {cfg.max_clients} browsers'))))
                await ws.close(1013, 'too many clients')
            return
        self._make_room(b)
        self.browsers.add(b)
        sender = asyncio.ensure_future(b.sender())
        try:
            await self._serve(b)
        except ConnectionClosed:
            pass
        except Exception as e:  # noqa: BLE001 - one connection's bug must never end the station
            self.log.error(f'{b.peer}: internal error {type(e).__name__}: {e}')
        finally:
            self.browsers.discard(b)
            b.close_link()
            for t in list(b.tasks):
                t.cancel()
            if b.closed:
                sender.cancel()
            else:
                b.closed = True
                b.wake.set()
                with contextlib.suppress(Exception):     # let the last replies go out, briefly
                    await asyncio.wait_for(sender, 1.0)
                sender.cancel()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(ws.close(), 1.0)
            if not ws.transport.is_closing():
                ws.transport.abort()

    def _make_room(self, new: Browser):
        waiting = sorted((x for x in self.browsers if not x.authed and not x.closed), key=lambda x: x.connected)
        for x in waiting[:max(0, len(waiting) - self.config.max_pending + 1)]:
            self.stats['pending_dropped'] += 1
            x.put(_text(p.reply_object(None, error=(p.TOO_MANY_CLIENTS, 'too many browsers waiting to '
                                                    'authenticate; closing the oldest'))), droppable=False)
            asyncio.get_running_loop().call_later(0.2, x.abort)

    async def _recv(self, b: Browser):
        """The next browser message, or None when the connection ended; enforces the auth time-out."""
        if b.authed:
            return await b.ws.recv()
        left = self.config.auth_timeout_s - (time.monotonic() - b.connected)
        try:
            return await asyncio.wait_for(b.ws.recv(), max(left, 0.0))
        except asyncio.TimeoutError:
            self.stats['auth_timeouts'] += 1
            b.put(_text(p.reply_object(None, error=(p.UNAUTHENTICATED, f'no auth within '
                                                    f'{self.config.auth_timeout_s:g} s; closing'))), False)
            return None

    async def _serve(self, b: Browser):
        while not b.closed:
            msg = await self._recv(b)
            if msg is None:
                return
            if isinstance(msg, bytes):
                err = p.ProtocolError(p.INVALID_REQUEST, 'binary frames are not accepted: send JSON text')
            else:
                err = None
                try:
                    req = p.parse_request(msg, allowed=BROWSER_COMMANDS)
                except p.ProtocolError as e:
                    err = e
            if err is not None:
                self.stats['bad_requests'] += 1
                b.put(_text(p.reply_object(err.id, error=(err.code, err.message))), False)
                if not b.authed and not await self._failed(b):
                    return
                continue
            if req.command == 'auth' and not b.authed:
                if not await self._authenticate(b, req):
                    if not await self._failed(b):
                        return
                continue
            if not b.authed:
                b.put(_text(p.reply_object(req.id, error=(
                    p.UNAUTHENTICATED, 'send the token first: {"id": 1, "command": "auth", "args": '
                    '{"token": "..."}}'))), False)
                if not await self._failed(b):
                    return
                continue
            self.stats['commands'] += 1
            await self._forward(b, req.id, req.command, req.args)

    async def _failed(self, b: Browser) -> bool:
        """Count an authentication failure; False (and the connection closes) once they are used up."""
        b.failures += 1
        self.stats['auth_failures'] += 1
        if b.failures >= self.config.max_auth_failures:
            b.put(_text(p.reply_object(None, error=(p.UNAUTHORIZED, f'{b.failures} failed attempts; closing'))),
                  False)
            return False
        return True

    def comm_port(self) -> int:
        cfg = self.config
        if cfg.comm_port:
            return cfg.comm_port
        if not cfg.comm_port_file:
            raise OSError('no Communication port configured (comm_port or comm_port_file)')
        try:
            return int(pathlib.Path(cfg.comm_port_file).read_text().strip())
        except (OSError, ValueError):
            raise OSError(f'Communication has not written its port to {cfg.comm_port_file} yet') from None

    async def _authenticate(self, b: Browser, req: p.Request) -> bool:
        """Open the TCP link and authenticate there with the browser's token; True when accepted."""
        cfg = self.config
        try:
            port = self.comm_port()
            b.reader, b.writer = await asyncio.wait_for(
                asyncio.open_connection(cfg.comm_host, port, limit=1 << 21), cfg.comm_timeout_s)
            b.writer.write(p.encode_request(0, 'auth', {'token': req.args['token']}))
            await b.writer.drain()
            reply = await asyncio.wait_for(self._read_reply(b, 0), cfg.comm_timeout_s)
        except (OSError, asyncio.TimeoutError, ConnectionError, ValueError) as e:
            b.close_link()
            self.stats['comm_unavailable'] += 1
            why = str(e) or type(e).__name__
            b.put(_text(p.reply_object(req.id, error=(p.UNAVAILABLE, f'the Communication link is not reachable '
                                                      f'({why[:200]})'))), False)
            return False
        if 'result' not in reply or not reply['result'].get('authenticated'):
            b.close_link()
            err = reply.get('error') or {}
            self.stats['auth_refused'] += 1
            b.put(_text(p.reply_object(req.id, error=(err.get('code', p.UNAUTHORIZED),
                                                      err.get('message', 'not authenticated')))), False)
            return False
        b.authed = True
        self.stats['authenticated'] += 1
        self.log.info(f'{b.peer}: authenticated through the Communication link')
        result = dict(reply['result'], commands=sorted(BROWSER_COMMANDS))
        b.put(_text(p.reply_object(req.id, result)), False)
        for t in (self._link_reader(b), self._link_pinger(b)):
            task = asyncio.ensure_future(t)
            b.tasks.add(task)
        b.writer.write(p.encode_request(-1, 'subscribe', {'streams': list(p.STREAMS)}))
        b.writer.write(p.encode_request(-2, 'inspections', {'last': 20}))
        diag = list(self.live.diagnostics)
        if diag:
            b.put(_text({'stream': 'diagnostics', 'data': diag}))
        return True

    async def _read_reply(self, b: Browser, rid):
        while True:
            line = await b.reader.readline()
            if not line:
                raise ConnectionError('Communication closed the connection')
            obj = json.loads(line)
            if isinstance(obj, dict) and obj.get('id') == rid:
                return obj

    async def _forward(self, b: Browser, browser_id, command: str, args: dict):
        if b.writer is None:
            b.put(_text(p.reply_object(browser_id, error=(p.UNAVAILABLE, 'the Communication link is closed'))),
                  False)
            return
        tid = next(b.ids)
        b.pending[tid] = browser_id
        b.writer.write(p.encode_request(tid, command, args))
        await b.writer.drain()              # back-pressure: Communication limits what is in flight

    async def _link_reader(self, b: Browser):
        """Communication's lines to this browser: replies (with the browser's id again) and streams."""
        try:
            while True:
                line = await b.reader.readline()
                if not line:
                    break
                try:
                    obj = json.loads(line)
                except ValueError:
                    continue
                if not isinstance(obj, dict):
                    continue
                if 'stream' in obj:
                    if obj['stream'] == 'telemetry':
                        self.last_status = line.decode().rstrip('\n')
                    b.put(line.decode().rstrip('\n'))
                    continue
                rid = obj.get('id')
                if rid == -2 and 'result' in obj:
                    b.put(_text({'stream': 'inspections', 'data': obj['result'].get('samples', [])}))
                    continue
                if not isinstance(rid, int) or rid <= 0:
                    if rid is None and 'error' in obj:     # Communication closes the link (idle, limits)
                        b.put(_text(obj), False)
                    continue
                if rid in b.pending:
                    obj['id'] = b.pending.pop(rid)
                    b.put(_text(obj), False)
        except (ConnectionError, OSError, asyncio.IncompleteReadError, ValueError):
            pass
        if not b.closed:
            b.put(_text(p.reply_object(None, error=(p.UNAVAILABLE, 'the Communication link closed'))), False)
            await asyncio.sleep(0.2)
            with contextlib.suppress(Exception):
                await b.ws.close(1011, 'Communication link closed')

    async def _link_pinger(self, b: Browser):
        while b.writer is not None:
            await asyncio.sleep(self.config.ping_interval_s)
            if b.writer is None:
                break
            with contextlib.suppress(Exception):
                b.writer.write(p.encode_request(-3, 'ping'))

    # ---- live frames ---------------------------------------------------------------------------
    async def _pusher(self):
        period = 1.0 / self.config.push_rate_hz
        while True:
            await asyncio.sleep(period)
            self.push_now()

    def push_now(self):
        if self.before_push is not None:
            try:
                self.before_push()
            except Exception as e:  # noqa: BLE001 - a bad message must not stop the frames
                self.stats['input_errors'] += 1
                self.log.warning(f'reading the topics failed: {type(e).__name__}: {e}')
        frame = self.live.frame()
        diag = self.live.take_diagnostics()
        authed = [b for b in self.browsers if b.authed and not b.closed]
        if frame is not None:
            self.stats['live_frames'] += 1
            text = _text({'stream': 'live', 'data': frame})
            for b in authed:
                b.put(text)
        if diag:
            text = _text({'stream': 'diagnostics', 'data': diag})
            for b in authed:
                b.put(text)
        now = time.monotonic()
        for b in authed:                     # a browser whose queue stays full is cut off even between frames
            if not b.closed and b.over_since is not None and now - b.over_since > self.config.write_timeout_s:
                self.stats['slow_dropped'] += 1
                self.log.warning(f'{b.peer}: not reading (queued {b.queued} bytes), cut off')
                b.abort()

    def memory(self) -> dict:
        """Bytes queued per browser (the station's own buffers; the sockets' are the kernel's)."""
        return {b.peer: b.queued for b in self.browsers}
