"""The Communication server: asyncio TCP, newline-delimited JSON, without ROS.

:class:`CommServer` owns the sockets, the authentication, the limits and the streams; the node
(:mod:`kamanbare_mission.communication_node`) gives it two callables — ``send_to_mission(lines)``
(a list of request lines, without newlines, to send as one message) and ``mission_available()`` —
and feeds it Mission Control's replies, status and inspection records (``on_reply``,
``on_status``, ``on_inspection``, to be called in the server's event loop).
PROTOCOL.md is the contract; this module is its server side.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
from dataclasses import dataclass
import hmac
import itertools
import json
import logging
import math
import os
import socket
import time

from . import protocol as p

PROTOCOL_VERSION = 1


@dataclass
class ServerConfig:
    host: str = '127.0.0.1'
    port: int = 7800
    max_clients: int = 8
    max_auth_failures: int = 3
    auth_timeout_s: float = 10.0
    idle_timeout_s: float = 60.0
    mission_timeout_s: float = 2.0
    write_timeout_s: float = 5.0
    max_buffer_bytes: int = 1 << 20
    max_inflight: int = 64
    inspections_kept: int = 1000
    max_unauthenticated: int = 8             # connections waiting for auth, in total (the oldest is dropped)
    max_unauthenticated_per_source: int = 4  # ... from one address (the oldest from it is dropped)
    auth_backoff_s: float = 0.1              # wait after the first wrong token from an address; doubles
    auth_backoff_max_s: float = 2.0          # longest wait; an attempt that would wait longer is refused
    auth_global_rate: float = 10.0           # token checks per second in total while wrong tokens are recent
    auth_forget_s: float = 60.0              # an address's wrong tokens are forgotten after this quiet time
    max_total_buffer_bytes: int = 16 << 20   # output backlog of all clients together
    close_grace_s: float = 1.0               # a closing connection not reading its last lines is aborted


class AuthLimiter:
    """Slows token guessing down across connections: per source address and in total.

    Every ``auth`` attempt reserves a time slot (:meth:`reserve`); after ``n`` recent wrong tokens
    from an address its attempts are spaced ``backoff * 2**(n-1)`` apart (at most ``backoff_max``),
    and while any wrong token is recent, all attempts together at most ``global_rate`` per second.
    An attempt whose slot is more than ``backoff_max`` away is refused at once, so waiting
    connections never pile up. A correct token does not clear an address's record (anyone on that
    address could be the guesser); it is forgotten after ``forget`` quiet seconds.
    """

    MAX_SOURCES = 4096

    def __init__(self, backoff: float, backoff_max: float, global_rate: float, forget: float,
                 clock=time.monotonic):
        self.backoff, self.backoff_max, self.forget, self.clock = backoff, backoff_max, forget, clock
        self.global_spacing = 1.0 / global_rate if global_rate > 0 else 0.0
        # source -> [failures, next_ok, last_failure, pending, last_check]
        self.sources: dict[str, list] = {}
        self.global_next_ok = 0.0
        self.global_last_failure = -math.inf
        self.global_last_check = -math.inf

    def _delay(self, failures: int) -> float:
        return min(self.backoff_max, self.backoff * 2 ** min(failures - 1, 60)) if failures > 0 else 0.0

    def _entry(self, source: str, now: float) -> list:
        e = self.sources.get(source)
        if e is not None and now - e[2] > self.forget and e[1] <= now and not e[3]:
            e = None
            del self.sources[source]
        if e is None:
            if len(self.sources) >= self.MAX_SOURCES:        # forget the stalest address
                del self.sources[min(self.sources, key=lambda k: self.sources[k][2])]
            e = self.sources[source] = [0, now, -math.inf, 0, -math.inf]
        return e

    def reserve(self, source: str) -> float | None:
        """Seconds to wait before checking this attempt's token, or None: refused, retry later."""
        now = self.clock()
        e = self._entry(source, now)
        guessing = now - self.global_last_failure <= self.forget
        start = max(now, e[1], self.global_next_ok if guessing else now)
        if start - now > self.backoff_max:
            return None
        e[1] = start + (self._delay(e[0] + e[3]) if e[0] else 0.0)   # as if every pending attempt fails too
        e[3] += 1
        if guessing:                        # global slots go in order of arrival, not at this source's slot
            self.global_next_ok = max(self.global_next_ok, now) + self.global_spacing
        return start - now

    def retry_in(self, source: str) -> float:
        """Seconds until :meth:`reserve` would accept an attempt from ``source``."""
        e = self.sources.get(source)
        slot = max(e[1] if e else 0.0, self.global_next_ok)
        return max(0.0, slot - self.clock() - self.backoff_max)

    def failure(self, source: str):
        now = self.clock()
        e = self._entry(source, now)
        e[0] += 1
        e[2] = self.global_last_failure = now
        e[1] = max(e[1], now + self._delay(e[0]))

    def check_wait(self, source: str) -> float:
        """Seconds still to wait before a check, measured from the previous actual check.

        The reserved slots space attempts out when the event loop is on time; this makes the spacing
        hold also when it is late (several slots due at once): checks from an address are at least
        ``backoff * 2**(failures-1)`` apart, all checks ``1/global_rate`` apart while guessing goes on.
        """
        now = self.clock()
        e = self._entry(source, now)
        wait = e[4] + self._delay(e[0]) - now
        if now - self.global_last_failure <= self.forget:
            wait = max(wait, self.global_last_check + self.global_spacing - now)
        return wait

    def checked(self, source: str):
        now = self.clock()
        self._entry(source, now)[4] = now
        self.global_last_check = now

    def done(self, source: str):
        """A reserved attempt is over (checked, or its connection went away)."""
        e = self.sources.get(source)
        if e is not None and e[3] > 0:
            e[3] -= 1


class _Close(Exception):
    """End this connection (after its last reply was written)."""


class Client:
    def __init__(self, server: CommServer, reader, writer):
        self.server, self.reader, self.writer = server, reader, writer
        peer = writer.get_extra_info('peername')
        self.peer = f'{peer[0]}:{peer[1]}' if isinstance(peer, tuple) else str(peer)
        self.source = str(peer[0]) if isinstance(peer, tuple) else str(peer)
        self.authed = False
        self.failures = 0
        self.streams: set = set()
        self.inflight = asyncio.Semaphore(server.config.max_inflight)
        self.tasks: set = set()
        self.dropped = 0
        self.closed = False
        self.closed_event = asyncio.Event()
        self.over_since: float | None = None     # since when its own backlog is over max_buffer_bytes
        self.connected = self.last_activity = time.monotonic()

    def backlog(self) -> int:
        return self.writer.transport.get_write_buffer_size() if not self.writer.transport.is_closing() else 0

    async def send(self, line: bytes):
        """Write a reply; wait for the socket only when the client is not reading (buffer above the limit)."""
        if self.closed:
            return
        self.writer.write(line)
        cfg = self.server.config
        if self.backlog() > cfg.max_buffer_bytes or self.server.total_backlog() > cfg.max_total_buffer_bytes:
            try:
                await asyncio.wait_for(self.writer.drain(), cfg.write_timeout_s)
            except (asyncio.TimeoutError, ConnectionError):
                self.server.log.warning(f'{self.peer}: not reading its replies, closed')
                self.close(abort=True)

    def push(self, line: bytes):
        """Write a stream line; dropped (and counted) while the client, or all of them, are not keeping up."""
        if self.closed:
            return
        size = self.backlog()
        cfg = self.server.config
        if size > cfg.max_buffer_bytes or self.server.total_backlog() + len(line) > cfg.max_total_buffer_bytes:
            self.dropped += 1
            now = time.monotonic()
            if size <= cfg.max_buffer_bytes:
                self.over_since = None                  # dropped for the others' backlog, not its own
            elif self.over_since is None:
                self.over_since = now
            if size > 4 * cfg.max_buffer_bytes or (self.over_since is not None
                                                    and now - self.over_since > cfg.write_timeout_s):
                self.server.log.warning(f'{self.peer}: not reading its stream (backlog {size} bytes), closed')
                self.close(abort=True)
            return
        self.over_since = None
        self.writer.write(line)

    def close(self, abort: bool = False):
        """Close; the socket and its buffers are freed at once (``abort``) or after the grace period.

        A plain close waits for the output backlog to be sent: a client that never reads would keep
        the socket and the buffer forever, so the transport is aborted if still open after
        ``close_grace_s``.
        """
        transport = self.writer.transport
        if not self.closed:
            self.closed = True
            self.closed_event.set()
            self.writer.close()
        if abort:
            transport.abort()
        elif not getattr(self, '_abort_scheduled', False):
            self._abort_scheduled = True
            with contextlib.suppress(RuntimeError):
                asyncio.get_running_loop().call_later(self.server.config.close_grace_s, transport.abort)


class CommServer:
    def __init__(self, config: ServerConfig, token: str, send_to_mission, mission_available, log=None):
        if not token or len(token) < 8:
            raise ValueError('the shared token must have at least 8 characters')
        self.config = config
        self._token = token.encode()
        self.send_to_mission = send_to_mission
        self.mission_available = mission_available
        self.log = log or logging.getLogger('communication')
        self.clients: set[Client] = set()
        self.pending: dict[str, asyncio.Future] = {}
        self.status: dict | None = None
        self.inspections = collections.deque(maxlen=config.inspections_kept)
        self._prefix = f'comm-{os.getpid()}-{id(self) & 0xffff:x}-'
        self._ids = itertools.count(1)
        self.server = None
        self.port = None
        self.stats = collections.Counter()
        self._outbox: list = []
        self.conns: set[Client] = set()          # every connection until its socket is closed
        self.auth_log = collections.deque(maxlen=1000)   # (time, source, ok) of the latest token checks
        self.limiter = AuthLimiter(config.auth_backoff_s, config.auth_backoff_max_s, config.auth_global_rate,
                                   config.auth_forget_s)

    def total_backlog(self) -> int:
        return sum(c.backlog() for c in self.clients)

    def open_sockets(self) -> int:
        """Connections whose socket is still open (closing ones included)."""
        return len(self.conns)

    async def start(self):
        self.server = await asyncio.start_server(self._handle, self.config.host, self.config.port,
                                                 limit=p.MAX_LINE_BYTES + 1, reuse_address=True)
        self.port = self.server.sockets[0].getsockname()[1]
        self._watchdog_task = asyncio.ensure_future(self._watchdog())
        return self.port

    async def close(self):
        if getattr(self, '_watchdog_task', None) is not None:
            self._watchdog_task.cancel()
        if self.server is not None:
            self.server.close()
        for c in list(self.conns):
            c.close(abort=True)
        deadline = time.monotonic() + 2.0
        while self.conns and time.monotonic() < deadline:     # let each connection's handler finish
            await asyncio.sleep(0.01)
        if self.server is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.server.wait_closed(), 2.0)

    # ---- data from Mission Control (call in the loop) ----------------------------------------
    def on_reply(self, text: str):
        """A reply message as JSON text: one reply object or an array of them."""
        try:
            obj = json.loads(text)
        except (ValueError, RecursionError):
            return
        for item in obj if isinstance(obj, list) else [obj]:
            self.on_reply_object(item)

    def on_reply_object(self, item):
        """One reply object ({"id", "result"} or {"id", "error"}) to the request it answers."""
        if not isinstance(item, dict):
            return
        try:
            fut = self.pending.get(item.get('id'))
        except TypeError:                       # an unhashable id: not one of ours
            return
        if fut is not None and not fut.done():
            fut.set_result(item)

    def push_stream(self, stream: str, data: dict):
        """A record for the clients subscribed to ``stream`` (goal feedback and results: 'goals')."""
        self._push(stream, data)

    def _queue_for_mission(self, request: bytes):
        """Requests made in one event-loop pass go to Mission Control as one message (a JSON array)."""
        self._outbox.append(request.rstrip(b'\n'))
        if len(self._outbox) == 1:
            asyncio.get_running_loop().call_soon(self._flush)

    def _flush(self):
        batch, self._outbox = self._outbox, []
        n = p.MAX_BATCH_ITEMS
        for i in range(0, len(batch), n):
            self.send_to_mission(batch[i:i + n])

    def on_status(self, text: str):
        obj = self._parse_record(text)
        if obj is not None:
            self.on_status_record(obj)

    def on_status_record(self, obj: dict):
        """Mission Control's status as the telemetry object (status_msg.to_dict); ``last_inspection``
        is the newest sample of the inspection stream when the status has none."""
        if obj.get('last_inspection') is None and self.inspections:
            obj = dict(obj, last_inspection=self.inspections[-1])
        self.status = obj
        self._push('telemetry', obj)

    def on_inspection(self, text: str):
        obj = self._parse_record(text)
        if obj is not None:
            self.on_inspection_record(obj)

    def on_inspection_record(self, obj: dict):
        """An inspection sample as the protocol's record (mission_bridge.sample_dict)."""
        self.inspections.append(obj)
        self._push('inspection', obj)

    @staticmethod
    def _parse_record(text):
        try:
            obj = json.loads(text)
        except (ValueError, RecursionError):
            return None
        return obj if isinstance(obj, dict) else None

    def _push(self, stream, obj):
        targets = [c for c in self.clients if stream in c.streams]
        if targets:
            line = p.encode_push(stream, obj)
            for c in targets:
                c.push(line)

    # ---- connections ---------------------------------------------------------------------------
    async def _handle(self, reader, writer):
        sock = writer.get_extra_info('socket')
        if sock is not None:
            with contextlib.suppress(OSError, AttributeError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_KEEPIDLE, 10)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_KEEPINTVL, 5)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_KEEPCNT, 3)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        c = Client(self, reader, writer)
        self.conns.add(c)
        try:
            if sum(1 for x in self.clients if x.authed) >= self.config.max_clients:
                self.stats['refused_full'] += 1
                self.log.warning(f'{c.peer}: refused, already {self.config.max_clients} authenticated clients')
                writer.write(p.encode_error(None, p.TOO_MANY_CLIENTS, f'at most {self.config.max_clients} clients'))
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(writer.drain(), 1.0)
                return
            self._make_room_for_unauthenticated(c)
            self.clients.add(c)
            self.stats['connections'] += 1
            self.log.info(f'{c.peer}: connected ({len(self.clients)} clients)')
            try:
                await self._serve(c)
            except _Close:
                pass
            except (ConnectionError, OSError, asyncio.IncompleteReadError):
                pass
            except Exception as e:  # noqa: BLE001 - one connection's bug must never end the server
                self.log.error(f'{c.peer}: internal error {type(e).__name__}: {e}')
                with contextlib.suppress(Exception):
                    writer.write(p.encode_error(None, p.INTERNAL, 'internal error; connection closed'))
            finally:
                self.clients.discard(c)
                for t in list(c.tasks):
                    t.cancel()
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(writer.drain(), 0.5)
                self.log.info(f'{c.peer}: disconnected')
        finally:
            c.close()
            try:
                await asyncio.wait_for(writer.wait_closed(), self.config.close_grace_s)
            except Exception:  # noqa: BLE001 - a timeout, or the peer reset: free the socket now
                writer.transport.abort()
            self.conns.discard(c)

    def _make_room_for_unauthenticated(self, new: Client):
        """Unauthenticated connections are limited per source and in total: the oldest gives way.

        Dropping the oldest (not refusing the newest) means connections held open without
        authenticating can never keep a client with the token out: it connects and authenticates
        at once, an idle squatter has been waiting longest.
        """
        cfg = self.config
        pending = sorted((x for x in self.clients if not x.authed and not x.closed), key=lambda x: x.connected)
        same = [x for x in pending if x.source == new.source]
        victims = same[:max(0, len(same) - cfg.max_unauthenticated_per_source + 1)]
        rest = [x for x in pending if x not in victims]
        victims += rest[:max(0, len(rest) - cfg.max_unauthenticated + 1)]
        for x in victims:
            self.stats['unauthenticated_dropped'] += 1
            self.log.warning(f'{x.peer}: not authenticated, dropped for a newer connection')
            with contextlib.suppress(Exception):
                x.writer.write(p.encode_error(None, p.TOO_MANY_CLIENTS,
                                              'too many unauthenticated connections; closing the oldest'))
            x.close()

    async def _serve(self, c: Client):
        # No per-line timeout task (asyncio.wait_for costs a task per line): the watchdog closes
        # connections that stay silent, and this read then ends.
        while not c.closed:
            try:
                line = await c.reader.readuntil(b'\n')
            except asyncio.LimitOverrunError:
                self.stats['too_long'] += 1
                await c.send(p.encode_error(None, p.LINE_TOO_LONG,
                                            f'request line longer than {p.MAX_LINE_BYTES} bytes; closing'))
                return
            except asyncio.IncompleteReadError:
                return                              # end of stream (a partial last line is ignored)
            c.last_activity = time.monotonic()
            line = line[:-1]
            if line.endswith(b'\r'):
                line = line[:-1]
            if not line.strip():
                continue
            self.stats['requests'] += 1
            await self._dispatch(c, line)

    async def _watchdog(self):
        """Close connections that do not authenticate in time, or stay silent too long once authenticated."""
        cfg = self.config
        period = min(max(min(cfg.auth_timeout_s, cfg.idle_timeout_s) / 4, 0.02), 1.0)
        while True:
            await asyncio.sleep(period)
            now = time.monotonic()
            for c in list(self.clients):
                if c.closed:
                    continue
                silent = now - c.last_activity
                if not c.authed and now - c.connected > cfg.auth_timeout_s:
                    self.stats['auth_timeouts'] += 1
                    c.writer.write(p.encode_error(None, p.UNAUTHENTICATED,
                                                  f'no auth request within {cfg.auth_timeout_s:g} s; closing'))
                    c.close()
                elif c.authed and silent > cfg.idle_timeout_s:
                    self.stats['idle_closed'] += 1
                    c.writer.write(p.encode_error(None, p.IDLE_TIMEOUT,
                                                  f'no request for {cfg.idle_timeout_s:g} s (send ping); closing'))
                    c.close()

    async def _auth_failed(self, c: Client, rid, code: str, message: str, force_close: bool = False):
        c.failures += 1
        self.stats['auth_failures'] += 1
        left = 0 if force_close else self.config.max_auth_failures - c.failures
        self.log.warning(f'{c.peer}: authentication failure {c.failures} ({code})')
        suffix = f'; {left} attempt(s) left' if left > 0 else '; closing'
        await c.send(p.encode_error(rid, code, message + suffix))
        if left <= 0:
            raise _Close()

    async def _auth(self, c: Client, req: p.Request):
        """Check a token (also on an authenticated connection: a wrong one closes it), rate-limited per source."""
        wait = self.limiter.reserve(c.source)
        if wait is None:
            self.stats['auth_throttled'] += 1
            retry = self.limiter.retry_in(c.source)
            await self._auth_failed(c, req.id, p.UNAUTHORIZED,
                                    f'too many wrong tokens from {c.source}; retry in {retry:.1f} s',
                                    force_close=c.authed)
            return
        try:
            if wait > 0:
                self.stats['auth_delayed'] += 1
            while wait > 0:
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(c.closed_event.wait(), wait)
                if c.closed:
                    raise _Close()
                wait = self.limiter.check_wait(c.source)
            self.stats['auth_checks'] += 1
            self.limiter.checked(c.source)
            ok = hmac.compare_digest(self._token, req.args['token'].encode('utf-8', 'surrogatepass'))
            self.auth_log.append((self.limiter.clock(), c.source, ok))
            if not ok:
                self.limiter.failure(c.source)
        finally:
            self.limiter.done(c.source)
        if not ok:
            await self._auth_failed(c, req.id, p.UNAUTHORIZED, 'wrong token', force_close=c.authed)
            return
        if not c.authed and sum(1 for x in self.clients if x.authed) >= self.config.max_clients:
            self.stats['refused_full'] += 1
            await c.send(p.encode_error(req.id, p.TOO_MANY_CLIENTS,
                                        f'at most {self.config.max_clients} clients; closing'))
            raise _Close()
        if not c.authed:
            c.authed = True
            self.log.info(f'{c.peer}: authenticated')
        await c.send(p.encode_result(req.id, {'authenticated': True, 'protocol': PROTOCOL_VERSION,
                                              'commands': sorted(p.COMMANDS)}))

    async def _dispatch(self, c: Client, line: bytes):
        try:
            req = p.parse_request(line)
        except p.ProtocolError as e:
            self.stats['bad_requests'] += 1
            if not c.authed:
                await self._auth_failed(c, e.id, e.code, e.message)
            else:
                await c.send(p.encode_error(e.id, e.code, e.message))
            return
        if req.command == 'auth':
            await self._auth(c, req)
            return
        if not c.authed:
            await self._auth_failed(c, req.id, p.UNAUTHENTICATED,
                                    'authenticate first: {"id": ..., "command": "auth", "args": {"token": ...}}')
            return
        if p.COMMANDS[req.command].target == 'mission':
            await c.inflight.acquire()             # back-pressure: stop reading while too many are pending
            task = asyncio.ensure_future(self._mission(c, req))
            c.tasks.add(task)
            task.add_done_callback(c.tasks.discard)
            return
        await c.send(self._local(c, req))

    def _local(self, c: Client, req: p.Request) -> bytes:
        cmd, args = req.command, req.args
        if cmd == 'ping':
            return p.encode_result(req.id, {'pong': True, 'mission_control': bool(self.mission_available())})
        if cmd == 'status':
            if self.status is None:
                return p.encode_error(req.id, p.UNAVAILABLE, 'no status from Mission Control yet')
            return p.encode_result(req.id, self.status)
        if cmd == 'inspections':
            return p.encode_result(req.id, {'samples': list(self.inspections)[-args['last']:]})
        if cmd == 'subscribe':
            c.streams.update(args['streams'])
            line = p.encode_result(req.id, {'streams': sorted(c.streams)})
            if 'telemetry' in args['streams'] and self.status is not None:
                c.writer.write(line)
                line = p.encode_push('telemetry', self.status)
            return line
        if cmd == 'unsubscribe':
            c.streams.difference_update(args['streams'])
            return p.encode_result(req.id, {'streams': sorted(c.streams)})
        raise AssertionError(cmd)

    async def _mission(self, c: Client, req: p.Request):
        iid = None
        try:
            if not self.mission_available():
                await c.send(p.encode_error(req.id, p.UNAVAILABLE, 'Mission Control is not connected'))
                return
            iid = f'{self._prefix}{next(self._ids)}'
            fut = asyncio.get_running_loop().create_future()
            self.pending[iid] = fut
            self._queue_for_mission(p.encode_request(iid, req.command, req.args))
            try:
                reply = await asyncio.wait_for(fut, self.config.mission_timeout_s)
            except asyncio.TimeoutError:
                self.stats['mission_timeouts'] += 1
                limit = self.config.mission_timeout_s
                await c.send(p.encode_error(req.id, p.TIMEOUT, f'no reply from Mission Control within {limit:g} s'))
                return
            if isinstance(reply.get('result'), dict):
                await c.send(p.encode_result(req.id, reply['result']))
            else:
                err = reply.get('error') if isinstance(reply.get('error'), dict) else {}
                code = err.get('code') if isinstance(err.get('code'), str) else p.INTERNAL
                message = err.get('message') if isinstance(err.get('message'), str) else 'malformed reply'
                await c.send(p.encode_error(req.id, code, message[:1000]))
        finally:
            if iid is not None:
                self.pending.pop(iid, None)
            c.inflight.release()
