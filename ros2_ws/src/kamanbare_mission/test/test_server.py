"""The Communication server over real loopback sockets, with a ROS-free stand-in for Mission Control.

The stand-in runs the real state machine behind the same JSON line interface as mission_control.
"""

import asyncio
import json
import random

import pytest

from kamanbare_mission import protocol as p
from kamanbare_mission.server import CommServer, ServerConfig
from kamanbare_mission.state_machine import MissionConfig, MissionStateMachine

TOKEN = 'test-token-123456'


class FakeMission:
    def __init__(self, answer=True):
        self.sm = MissionStateMachine(MissionConfig(startup_grace_s=1e9))
        self.answer = answer
        self.available = True
        self.received = []
        self.messages = 0
        self.server = None

    def send(self, lines: list):
        self.received.extend(lines)
        self.messages += 1
        if not self.answer:
            return
        out = []
        for req in p.parse_batch(b'[' + b','.join(lines) + b']', allowed=p.MISSION_COMMANDS):
            assert not isinstance(req, p.ProtocolError), req.message     # the server sends only valid ones
            o = self.sm.command(req.command, req.args, 0.0)
            out.append(p.reply_object(req.id, o.as_dict()) if o.ok else
                       p.reply_object(req.id, error=(p.REFUSED, o.message)))
        asyncio.get_running_loop().call_soon(self.server.on_reply, json.dumps(out if len(out) > 1 else out[0]))


def run(coro_fn, answer=True, limit_s=30, **cfg):
    async def main():
        mission = FakeMission(answer)
        server = CommServer(ServerConfig(port=0, **cfg), TOKEN, mission.send, lambda: mission.available)
        mission.server = server
        await server.start()
        try:
            await asyncio.wait_for(coro_fn(server, mission), limit_s)
        finally:
            await server.close()
    asyncio.run(main())


class Conn:
    def __init__(self, reader, writer):
        self.r, self.w = reader, writer

    @classmethod
    async def open(cls, server, auth=True):
        r, w = await asyncio.open_connection('127.0.0.1', server.port, limit=1 << 22)
        c = cls(r, w)
        if auth:
            rep = await c.call('a', 'auth', token=TOKEN)
            assert rep['result']['authenticated'] is True
        return c

    async def send_raw(self, data: bytes):
        self.w.write(data)
        await self.w.drain()

    async def read(self, timeout=5.0):
        line = await asyncio.wait_for(self.r.readline(), timeout)
        return json.loads(line) if line else None

    async def call(self, rid, command, **args):
        await self.send_raw(p.encode_request(rid, command, args))
        while True:
            msg = await self.read()
            if msg is None or 'stream' not in msg:
                return msg

    async def closed(self, timeout=5.0):
        data = await asyncio.wait_for(self.r.read(), timeout)
        return data == b''


def test_auth_then_commands_and_mission_round_trip():
    async def body(server, mission):
        c = await Conn.open(server)
        assert (await c.call(1, 'ping'))['result']['pong'] is True
        assert (await c.call(2, 'status'))['error']['code'] == p.UNAVAILABLE
        server.on_status(json.dumps({'state': 'idle', 'height_m': 0.0}))
        assert (await c.call(3, 'status'))['result']['state'] == 'idle'
        rep = await c.call('x7', 'climb_to', height=2.0)
        assert rep == {'id': 'x7', 'result': {'accepted': True, 'state': 'climbing',
                                              'message': 'climbing to 2 m from 0.000 m'}}
        rep = await c.call(5, 'inspect')
        assert rep['id'] == 5 and rep['error']['code'] == p.REFUSED and 'hold first' in rep['error']['message']
        assert (await c.call(6, 'stop'))['result']['state'] == 'idle'
        # internal ids never leak; the mission saw only validated requests with defaults filled
        sent = [json.loads(x) for x in mission.received]
        assert [s['command'] for s in sent] == ['climb_to', 'inspect', 'stop']
        assert all(s['id'].startswith('comm-') for s in sent)
    run(body)


def test_bad_input_gets_error_and_connection_survives():
    async def body(server, mission):
        c = await Conn.open(server)
        cases = [
            (b'{not json\n', p.PARSE_ERROR, None),
            (b'[]\n', p.INVALID_REQUEST, None),
            (b'{"id": 4, "command": "dance"}\n', p.UNKNOWN_COMMAND, 4),
            (b'{"id": 5, "command": "climb_to", "args": {"height": "high"}}\n', p.INVALID_ARGS, 5),
            (b'{"id": 6, "command": "climb_to", "args": {"height": -2}}\n', p.INVALID_ARGS, 6),
            (b'{"id": 7, "command": "climb_to", "args": {"height": 1000}}\n', p.INVALID_ARGS, 7),
            (b'\xff\xfe\xfd\n', p.PARSE_ERROR, None),
        ]
        for data, code, rid in cases:
            await c.send_raw(data)
            rep = await c.read()
            assert rep['error']['code'] == code and rep['id'] == rid, (data, rep)
        await c.send_raw(b'\n\r\n')                  # blank lines are ignored
        assert (await c.call(9, 'ping'))['id'] == 9
        assert mission.received == []               # nothing invalid reached Mission Control
    run(body)


def test_wrong_token_closes_after_three_failures():
    async def body(server, mission):
        c = await Conn.open(server, auth=False)
        rep = await c.call(1, 'status')
        assert rep['error']['code'] == p.UNAUTHENTICATED and '2 attempt(s) left' in rep['error']['message']
        rep = await c.call(2, 'auth', token='wrong-token')
        assert rep['error']['code'] == p.UNAUTHORIZED and TOKEN not in json.dumps(rep)
        rep = await c.call(3, 'auth', token='still-wrong')
        assert rep['error']['code'] == p.UNAUTHORIZED and 'closing' in rep['error']['message']
        assert await c.closed()
        assert server.stats['auth_failures'] == 3
        c2 = await Conn.open(server)                # the right token still works
        assert (await c2.call(1, 'ping'))['result']['pong']
    run(body)


def test_oversized_line_closes():
    async def body(server, mission):
        c = await Conn.open(server)
        await c.send_raw(b'{"id": 1, "command": "ping", "args": {"x": "' + b'a' * 70000 + b'"}}\n')
        rep = await c.read()
        assert rep['error']['code'] == p.LINE_TOO_LONG
        assert await c.closed()
        c = await Conn.open(server)                 # just under the limit: an ordinary error, kept open
        await c.send_raw(b'{"id": 1, "command": "ping", "args": {"x": "' + b'a' * 60000 + b'"}}\n')
        assert (await c.read())['error']['code'] == p.INVALID_ARGS
        assert (await c.call(2, 'ping'))['result']['pong']
    run(body)


def test_too_many_clients():
    async def body(server, mission):
        conns = [await Conn.open(server) for _ in range(3)]
        extra = await Conn.open(server, auth=False)
        rep = await extra.read()
        assert rep['error']['code'] == p.TOO_MANY_CLIENTS
        assert await extra.closed()
        conns[0].w.close()
        assert await eventually(lambda: len(server.clients) < 3), len(server.clients)
        again = await Conn.open(server)
        assert (await again.call(1, 'ping'))['result']['pong']
    run(body, max_clients=3)


def test_auth_and_idle_timeouts_close():
    async def body(server, mission):
        silent = await Conn.open(server, auth=False)
        rep = await silent.read()
        assert rep['error']['code'] == p.UNAUTHENTICATED and 'within' in rep['error']['message']
        assert await silent.closed()
        idle = await Conn.open(server)
        rep = await idle.read()
        assert rep['error']['code'] == p.IDLE_TIMEOUT
        assert await idle.closed()
    run(body, auth_timeout_s=0.3, idle_timeout_s=0.5)


def test_half_open_client_does_not_block_others():
    async def body(server, mission):
        half = await Conn.open(server)
        await half.send_raw(b'{"id": 1, "command": "pi')   # a partial line, then nothing
        half.w.transport.pause_reading()
        other = await Conn.open(server)
        for i in range(4):                                 # the other keeps talking
            assert (await other.call(i, 'ping'))['result']['pong']
            await asyncio.sleep(0.25)
        assert len(server.clients) == 1                    # the half-open one was closed by the idle timeout
    run(body, idle_timeout_s=0.5)


def test_mission_unavailable_and_timeout():
    async def body(server, mission):
        c = await Conn.open(server)
        mission.available = False
        assert (await c.call(1, 'hold'))['error']['code'] == p.UNAVAILABLE
        mission.available = True
        rep = await c.call(2, 'hold')
        assert rep['error']['code'] == p.TIMEOUT and server.pending == {}
    run(body, answer=False, mission_timeout_s=0.2)


def test_streams_pushed_and_slow_reader_dropped_not_blocking():
    async def body(server, mission):
        c = await Conn.open(server)
        rep = await c.call(1, 'subscribe', streams=['telemetry', 'inspection'])
        assert rep['result']['streams'] == ['inspection', 'telemetry']
        server.on_status(json.dumps({'state': 'climbing', 'height_m': 0.5}))
        server.on_inspection(json.dumps({'seq': 1, 'temperature_c': 21.0, 'height_m': 0.5}))
        server.on_status('not json')                          # ignored, never forwarded
        got = [await c.read(), await c.read()]
        assert got[0] == {'stream': 'telemetry', 'data': {'state': 'climbing', 'height_m': 0.5}}
        assert got[1]['stream'] == 'inspection' and got[1]['data']['seq'] == 1
        assert (await c.call(2, 'inspections', last=5))['result']['samples'][0]['seq'] == 1
        assert (await c.call(3, 'unsubscribe'))['result']['streams'] == []
        # a subscriber that never reads: its pushes are dropped, the server stays responsive
        slow = await Conn.open(server)
        await slow.call(1, 'subscribe', streams=['telemetry'])
        slow.w.transport.pause_reading()
        big = json.dumps({'state': 'idle', 'pad': 'x' * 50000})
        for _ in range(400):
            server.on_status(big)
            await asyncio.sleep(0)
        dropped = [cl.dropped for cl in server.clients]
        assert len(server.clients) == 2 and max(dropped) > 100, dropped   # dropped, not closed (< 4x buffer)
        assert (await c.call(4, 'ping'))['result']['pong']
    run(body, max_buffer_bytes=200000)


def test_random_garbage_lines_never_kill_the_server():
    rnd = random.Random(6)

    async def body(server, mission):
        c = await Conn.open(server)
        for _ in range(300):
            data = bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 200))).replace(b'\n', b' ')
            await c.send_raw(data + b'\n')
            rep = await c.read()
            assert 'error' in rep or 'result' in rep
        assert (await c.call('end', 'ping'))['result']['pong']
        assert mission.received == [] or all(p.parse_request(x.rstrip(b'\n')) for x in mission.received)
    run(body)


@pytest.mark.parametrize('n', [200])
def test_pipelined_requests_all_answered_once(n):
    async def body(server, mission):
        c = await Conn.open(server)
        data = b''.join(p.encode_request(i, 'set_gait' if i % 2 else 'ping', {'gait': 'walk'} if i % 2 else {})
                        for i in range(n))
        await c.send_raw(data)
        ids = sorted([(await c.read())['id'] for _ in range(n)])
        assert ids == list(range(n))
        assert len(mission.received) == n // 2 and mission.messages < n // 2   # batched into fewer messages
    run(body)


# ---- limits against hostile clients ---------------------------------------------------------------

async def open_from(server, source, auth=True):
    """A connection from another loopback address (127.0.0.x: all of 127/8 is the loopback interface)."""
    r, w = await asyncio.open_connection('127.0.0.1', server.port, local_addr=(source, 0), limit=1 << 22)
    c = Conn(r, w)
    if auth:
        rep = await c.call('a', 'auth', token=TOKEN)
        assert rep['result']['authenticated'] is True, rep
    return c


async def eventually(pred, timeout=20.0):
    """Wait (bounded) for the server to reach a state; the test then asserts on the state itself."""
    deadline = asyncio.get_running_loop().time() + timeout
    while not pred() and asyncio.get_running_loop().time() < deadline:
        await asyncio.sleep(0.02)
    return pred()


async def dropped(c, timeout=5.0) -> bool:
    """The server closed this connection, saying at most too_many_clients."""
    data = await asyncio.wait_for(c.r.read(), timeout)
    return c.r.at_eof() and (not data or p.TOO_MANY_CLIENTS.encode() in data)


def socket_fds() -> int:
    import os
    n = 0
    for fd in os.listdir('/proc/self/fd'):
        try:
            n += os.readlink(f'/proc/self/fd/{fd}').startswith('socket:')
        except OSError:
            pass
    return n


def test_squatting_unauthenticated_connections_never_lock_out_the_token_holder():
    """8 connections that never authenticate, reopened round after round: the good client always gets in."""
    rounds, served = 6, 0

    async def body(server, mission):
        nonlocal served
        squatters = []
        for _ in range(rounds):
            for s in squatters:
                s.w.close()
            squatters = [await Conn.open(server, auth=False) for _ in range(8)]
            await asyncio.sleep(0)
            good = await Conn.open(server)                  # connects and authenticates at once
            assert (await good.call(1, 'ping'))['result']['pong']
            served += 1
            good.w.close()
            pending = [c for c in server.clients if not c.authed and not c.closed]
            assert len(pending) <= server.config.max_unauthenticated_per_source
        # and the squatters were told why they were dropped
        rep = await squatters[0].read()
        assert rep is None or rep['error']['code'] == p.TOO_MANY_CLIENTS
        assert server.stats['unauthenticated_dropped'] >= rounds
    run(body, max_clients=8)
    print(f'\nlink: {rounds} rounds of 8 squatting connections, good client served {served} of {rounds}')
    assert served == rounds


def test_unauthenticated_limits_per_source_and_in_total():
    async def body(server, mission):
        a = [await open_from(server, '127.0.0.2', auth=False) for _ in range(5)]
        assert await dropped(a[0])                          # 3 per source: the two oldest dropped
        assert await dropped(a[1])
        b = [await open_from(server, f'127.0.0.{3 + i}', auth=False) for i in range(3)]

        def pending():
            return [c for c in server.clients if not c.authed and not c.closed]
        # 5 in total: 3 from .2 would make 6, the oldest went
        assert await eventually(lambda: len(pending()) == 5), len(pending())
        assert await dropped(a[2])
        assert all(not c.r.at_eof() for c in b)
        good = await open_from(server, '127.0.0.2')         # the source with squatters still gets a client in
        assert (await good.call(1, 'ping'))['result']['pong']
    run(body, max_unauthenticated=5, max_unauthenticated_per_source=3)


def test_token_guessing_slowed_across_connections_good_client_served():
    """8 connections x 3 wrong tokens at once from one address: the checks are spaced out, doubling."""
    results = {}

    async def body(server, mission):
        guessers = [await open_from(server, '127.0.0.2', auth=False) for _ in range(8)]
        t0 = asyncio.get_running_loop().time()
        for i, g in enumerate(guessers):
            g.w.write(b''.join(p.encode_request(k, 'auth', {'token': f'guess-{i}-{k}'}) for k in range(3)))
        replies = []
        for g in guessers:
            while (rep := await g.read(timeout=15)) is not None:
                replies.append(rep)
        good = await Conn.open(server)                     # another address: served
        assert (await good.call(1, 'ping'))['result']['pong']
        checks = [t for t, src, ok in server.auth_log if src == '127.0.0.2']
        gaps = [b - a for a, b in zip(checks, checks[1:])]
        cfg = server.config
        for k, gap in enumerate(gaps, start=1):            # at least base * 2^(k-1) between check k and k+1
            assert gap >= min(cfg.auth_backoff_max_s, cfg.auth_backoff_s * 2 ** (k - 1)) - 1e-6, (k, gaps)
        assert all(r['error']['code'] == p.UNAUTHORIZED for r in replies)
        results.update(tried=24, checked=len(checks), throttled=server.stats['auth_throttled'],
                       seconds=asyncio.get_running_loop().time() - t0)
    run(body, auth_backoff_s=0.05, auth_backoff_max_s=0.4, max_unauthenticated_per_source=8)
    print(f"\nlink: {results['tried']} token guesses over 8 connections, {results['checked']} checked, "
          f"{results['throttled']} refused 'retry later', in {results['seconds']:.2f} s; good client served")
    assert results['checked'] + results['throttled'] <= results['tried']


def test_auth_limiter_rate_with_a_simulated_clock():
    """A guesser retrying as fast as it is let through for 100 s: a handful of checks, not 21,300."""
    from kamanbare_mission.server import AuthLimiter
    now = [0.0]
    lim = AuthLimiter(0.1, 2.0, 10.0, 60.0, clock=lambda: now[0])
    checks, queued, t = 0, [], 0.0
    while t < 100.0:
        now[0] = t
        for due in [q for q in queued if q <= t]:          # attempts whose wait is over: wrong token
            queued.remove(due)
            w = lim.check_wait('attacker')
            if w > 0:
                queued.append(t + w)
                continue
            lim.checked('attacker')
            lim.failure('attacker')
            lim.done('attacker')
            checks += 1
        if len(queued) < 8:                                 # 8 connections, one attempt each in flight
            w = lim.reserve('attacker')
            if w is not None:
                queued.append(t + w)
        t += 0.001
    good = lim.reserve('base-station')
    print(f'\nlink: simulated guesser, {checks} token checks in 100 s (0.1 s doubling to 2 s); '
          f'another address waits {good:.2f} s')
    assert checks <= 100 / 2.0 + 8
    assert good is not None and good <= 0.1 + 1e-9


def test_second_auth_is_checked():
    async def body(server, mission):
        c = await Conn.open(server)
        rep = await c.call(2, 'auth', token=TOKEN)
        assert rep['result']['authenticated'] is True
        rep = await c.call(3, 'auth', token='not-the-token')
        assert rep['error']['code'] == p.UNAUTHORIZED and 'closing' in rep['error']['message']
        assert await c.closed()
    run(body)


def test_never_reading_clients_are_cut_off_and_their_memory_freed():
    """48 clients that never read (streams or replies): their sockets are closed, the backlog bounded.

    Those not reading replies are cut off after write_timeout_s; stream-only ones have their pushes
    dropped (own and total backlog limits) and are cut off by the idle timeout (they never ping).
    """
    n = 48
    seen = {}

    async def body(server, mission):
        base = socket_fds()
        good = await Conn.open(server)
        for k in range(50):
            server.on_inspection(json.dumps({'seq': k, 'pad': 'y' * 2000}))
        bad = []
        for i in range(n):
            c = await Conn.open(server)
            c.w.transport.pause_reading()
            bad.append(c)
            if i % 2:
                await c.send_raw(p.encode_request(1, 'subscribe', {'streams': ['telemetry']}))
            else:                                            # replies it will not read
                await c.send_raw(b''.join(p.encode_request(k, 'inspections', {'last': 1000}) for k in range(200)))
        async def keep_alive():                     # the reading client pings; the others stay silent
            while True:
                await asyncio.sleep(0.2)
                assert (await good.call('k', 'ping'))['result']['pong']
        pinger = asyncio.ensure_future(keep_alive())
        big = json.dumps({'state': 'idle', 'pad': 'x' * 60000})
        peak = 0
        for _ in range(600):
            server.on_status(big)
            peak = max(peak, server.total_backlog())
            await asyncio.sleep(0.005)
        assert await eventually(lambda: server.open_sockets() == 1), (server.open_sockets(), server.stats)
        pinger.cancel()
        assert (await good.call(9, 'ping'))['result']['pong']
        seen.update(peak=peak, open=server.open_sockets(), fds=socket_fds() - base)
        # the server side of every cut-off connection is gone: only our own client ends remain
        assert seen['fds'] <= n + 1 + 1
        for c in bad:
            c.w.transport.resume_reading()
            with pytest.raises((ConnectionError, AssertionError)):
                while True:                                  # buffered lines, then reset or EOF
                    line = await asyncio.wait_for(c.r.readline(), 10)
                    assert line, 'eof'
    cfg = dict(max_clients=64, max_buffer_bytes=200000, max_total_buffer_bytes=2000000, write_timeout_s=0.3,
               close_grace_s=0.3, idle_timeout_s=5.0)
    run(body, limit_s=120, **cfg)
    # bound: each client can pass the total check by at most one line before it is over its own limit
    print(f"\nlink: {n} never-reading clients: open sockets after {seen['open']} (the reading client), "
          f"peak output backlog {seen['peak'] / 1e6:.1f} MB (limit {cfg['max_total_buffer_bytes'] / 1e6:.1f} MB "
          f"total, {cfg['max_buffer_bytes'] / 1e6:.1f} MB per client)")
    assert seen['peak'] <= 4 * cfg['max_buffer_bytes'] * n


def test_idle_client_with_unsent_backlog_is_aborted():
    """The idle timeout closes a client that neither sends nor reads even though its buffer cannot drain."""
    async def body(server, mission):
        c = await Conn.open(server)
        await c.call(1, 'subscribe', streams=['telemetry'])
        c.w.transport.pause_reading()
        big = json.dumps({'state': 'idle', 'pad': 'x' * 60000})
        for _ in range(100):
            server.on_status(big)                            # more than the sockets hold: a backlog remains
            await asyncio.sleep(0)
        assert await eventually(lambda: server.open_sockets() == 0)
        assert server.stats['idle_closed'] == 1 and server.total_backlog() == 0
    run(body, idle_timeout_s=0.5, close_grace_s=0.3, max_buffer_bytes=1 << 22)


def test_token_never_logged():
    import logging

    class Capture(logging.Handler):
        def __init__(self):
            super().__init__(logging.DEBUG)
            self.text = []

        def emit(self, record):
            self.text.append(record.getMessage())

    cap = Capture()
    log = logging.getLogger('communication')
    log.addHandler(cap)
    log.setLevel(logging.DEBUG)
    try:
        async def body(server, mission):
            c = await Conn.open(server)
            await c.call(2, 'auth', token=TOKEN)
            bad = await Conn.open(server, auth=False)
            await bad.call(1, 'auth', token='guessed-token-xyz')
        run(body)
    finally:
        log.removeHandler(cap)
    text = '\n'.join(cap.text)
    assert 'authenticated' in text and TOKEN not in text and 'guessed-token-xyz' not in text
