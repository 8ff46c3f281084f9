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


def run(coro_fn, answer=True, **cfg):
    async def main():
        mission = FakeMission(answer)
        server = CommServer(ServerConfig(port=0, **cfg), TOKEN, mission.send, lambda: mission.available)
        mission.server = server
        await server.start()
        try:
            await asyncio.wait_for(coro_fn(server, mission), 30)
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
        await asyncio.sleep(0.2)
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
