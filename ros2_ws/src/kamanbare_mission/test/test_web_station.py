"""The browser base station over real loopback sockets, without ROS.

Behind it runs the real Communication server (the token, its limits), and behind that a ROS-free
stand-in for Mission Control that runs the real state machine (as test_server.py does), so the
commands the station relays are answered as in the robot. Raw sockets play the hostile browsers:
hand-made frames, oversized and malformed ones, clients that never read.
"""

import asyncio
import base64
import json
import os
import struct
import urllib.request

import pytest

from kamanbare_mission import protocol as p
from kamanbare_mission.server import CommServer, ServerConfig
from kamanbare_mission.state_machine import MissionConfig, MissionStateMachine
from kamanbare_mission.web_station import LiveData, WebConfig, WebStation

websockets = pytest.importorskip('websockets')
TOKEN = 'web-test-token-1234'


class Mission:
    """Mission Control's JSON interface over the real state machine (no ROS)."""

    def __init__(self):
        self.sm = MissionStateMachine(MissionConfig(startup_grace_s=1e9))
        self.server = None
        self.received = []

    def send(self, lines):
        out = []
        for req in p.parse_batch(b'[' + b','.join(lines) + b']', allowed=p.MISSION_COMMANDS):
            assert not isinstance(req, p.ProtocolError), req.message
            self.received.append(req.command)
            o = self.sm.command(req.command, req.args, 0.0)
            out.append(p.reply_object(req.id, o.as_dict()) if o.ok else p.reply_object(req.id, error=(p.REFUSED,
                                                                                                   o.message)))
        asyncio.get_running_loop().call_soon(self.server.on_reply, json.dumps(out if len(out) > 1 else out[0]))


def run(coro_fn, limit_s=60, comm=None, **cfg):
    async def main():
        mission = Mission()
        server = CommServer(ServerConfig(port=0, **(comm or {})), TOKEN, mission.send, lambda: True)
        mission.server = server
        cport = await server.start()
        server.on_status(json.dumps({'state': 'idle', 'height_m': 0.0, 'stamp': 0.0}))
        station = WebStation(WebConfig(port=0, comm_port=cport, **cfg))
        await station.start()
        try:
            await asyncio.wait_for(coro_fn(station, server, mission), limit_s)
        finally:
            await station.close()
            await server.close()
    asyncio.run(main())


async def connect(station, **kw):
    return await websockets.connect(f'ws://127.0.0.1:{station.port}/ws', max_size=1 << 24, **kw)


async def recv_json(ws, timeout=5.0, skip_streams=True):
    while True:
        msg = json.loads(await asyncio.wait_for(ws.recv(), timeout))
        if not (skip_streams and 'stream' in msg):
            return msg


async def auth(ws, token=TOKEN, rid='a'):
    await ws.send(json.dumps({'id': rid, 'command': 'auth', 'args': {'token': token}}))
    return await recv_json(ws)


async def call(ws, rid, command, **args):
    await ws.send(json.dumps({'id': rid, 'command': command, 'args': args}))
    while True:
        msg = await recv_json(ws)
        if msg.get('id') == rid:
            return msg


# ---- raw WebSocket frames (a client that does exactly what a test wants) --------------------------
def frame(payload: bytes, opcode=1, fin=True, mask=True, rsv=0):
    b0 = (0x80 if fin else 0) | rsv | opcode
    n = len(payload)
    m = 0x80 if mask else 0
    if n < 126:
        hdr = bytes([b0, m | n])
    elif n < 65536:
        hdr = bytes([b0, m | 126]) + struct.pack('!H', n)
    else:
        hdr = bytes([b0, m | 127]) + struct.pack('!Q', n)
    if mask:
        key = os.urandom(4)
        payload = bytes(c ^ key[i % 4] for i, c in enumerate(payload))
        hdr += key
    return hdr + payload


class Raw:
    @classmethod
    async def open(cls, station, rcvbuf=None, origin=None):
        import socket
        self = cls()
        sock = None
        if rcvbuf:
            sock = socket.socket()
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            sock.connect(('127.0.0.1', station.port))
            self.r, self.w = await asyncio.open_connection(sock=sock)
        else:
            self.r, self.w = await asyncio.open_connection('127.0.0.1', station.port)
        key = base64.b64encode(os.urandom(16)).decode()
        extra = f'Origin: {origin}\r\n' if origin else ''
        self.w.write((f'GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{station.port}\r\nUpgrade: websocket\r\n'
                      f'Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n{extra}\r\n')
                     .encode())
        await self.w.drain()
        head = await asyncio.wait_for(self.r.readuntil(b'\r\n\r\n'), 5)
        self.status = int(head.split()[1])
        return self

    async def send(self, data: bytes):
        self.w.write(data)
        await self.w.drain()

    async def read_frame(self, timeout=5.0):
        """(opcode, payload) of the server's next frame, or None at the end of the stream."""
        try:
            h = await asyncio.wait_for(self.r.readexactly(2), timeout)
        except asyncio.IncompleteReadError:
            return None
        n = h[1] & 0x7f
        if n == 126:
            n = struct.unpack('!H', await self.r.readexactly(2))[0]
        elif n == 127:
            n = struct.unpack('!Q', await self.r.readexactly(8))[0]
        return h[0] & 0x0f, await self.r.readexactly(n)

    async def close_code(self, timeout=5.0):
        """The close code the server sent (None when it just dropped the connection)."""
        while True:
            f = await self.read_frame(timeout)
            if f is None:
                return None
            if f[0] == 8:
                return struct.unpack('!H', f[1][:2])[0] if len(f[1]) >= 2 else None

    async def texts(self, timeout=5.0):
        out = []
        while True:
            f = await self.read_frame(timeout)
            if f is None or f[0] == 8:
                return out
            if f[0] == 1:
                out.append(json.loads(f[1]))


# ---- the page ------------------------------------------------------------------------------------
def test_the_page_and_nothing_else_is_served():
    async def body(station, server, mission):
        def get(path):
            try:
                with urllib.request.urlopen(f'http://127.0.0.1:{station.port}{path}', timeout=5) as r:
                    return r.status, r.headers, r.read()
            except urllib.error.HTTPError as e:
                return e.code, e.headers, e.read()
        status, headers, page = await asyncio.to_thread(get, '/')
        assert status == 200 and b'<canvas id="cpg"' in page
        assert "default-src 'self'" in headers['Content-Security-Policy']
        assert headers['Cache-Control'] == 'no-store'
        for path in ('/app.js', '/style.css'):
            assert (await asyncio.to_thread(get, path))[0] == 200
        for path in ('/../setup.py', '/web_station.py', '/etc/passwd', '/app.js/', '/%2e%2e/setup.py'):
            assert (await asyncio.to_thread(get, path))[0] == 404, path
        # no external resource in the page (the robot has no internet, and no CDN is trusted)
        for name in ('index.html', 'app.js', 'style.css'):
            text = (station.web_dir / name).read_text()
            assert 'http://' not in text.replace('http://127.0.0.1', '') and 'https://' not in text, name
    run(body)


def test_cross_origin_websocket_is_refused():
    async def body(station, server, mission):
        raw = await Raw.open(station, origin='http://attacker.example')
        assert raw.status == 403
        ok = await Raw.open(station, origin=f'http://127.0.0.1:{station.port}')
        assert ok.status == 101
    run(body)


# ---- authentication through the Communication link ------------------------------------------------
def test_wrong_token_is_refused_and_the_connection_closes_after_three_failures():
    async def body(station, server, mission):
        ws = await connect(station)
        r = await auth(ws, 'wrong-token-xyz', rid=1)
        assert r['id'] == 1 and r['error']['code'] == p.UNAUTHORIZED, r
        assert server.stats['auth_checks'] == 1           # checked by Communication, not by the station
        r = await call(ws, 2, 'stop')
        assert r['error']['code'] == p.UNAUTHENTICATED
        assert mission.received == []                      # nothing reached Mission Control
        await ws.send('not json')
        r = await recv_json(ws)
        assert r['error']['code'] == p.PARSE_ERROR
        r = await recv_json(ws)
        assert r['error']['code'] == p.UNAUTHORIZED and 'closing' in r['error']['message']
        with pytest.raises(websockets.ConnectionClosed):
            await recv_json(ws)
        print(f'\nstation stats {dict(station.stats)}; comm auth checks {server.stats["auth_checks"]}')
    run(body, comm={'auth_backoff_s': 0.01})


def test_commands_take_the_tcp_path_and_refusals_come_back():
    async def body(station, server, mission):
        ws = await connect(station)
        r = await auth(ws)
        assert r['result']['authenticated'] is True
        assert 'subscribe' not in r['result']['commands']
        r = await call(ws, 'h', 'hold')              # idle: nothing to hold -> the state machine refuses
        assert r['error']['code'] == p.REFUSED and 'no mission to hold' in r['error']['message'], r
        r = await call(ws, 's', 'stop')
        assert r['result']['accepted'] is True, r
        r = await call(ws, 7, 'set_gait', gait='trot', speed=0.05)
        assert r['id'] == 7 and r['result']['accepted'] is True, r
        assert mission.received == ['hold', 'stop', 'set_gait']
        # bad commands are refused by the protocol's parser and never sent on
        for req, code in (({'id': 8, 'command': 'fly'}, p.UNKNOWN_COMMAND),
                          ({'id': 9, 'command': 'climb_to', 'args': {'height': -1}}, p.INVALID_ARGS),
                          ({'id': 10, 'command': 'climb_to', 'args': {'height': 1e400}}, p.PARSE_ERROR),
                          ({'id': 11, 'command': 'subscribe', 'args': {'streams': ['telemetry']}}, p.UNKNOWN_COMMAND),
                          ({'id': 12, 'command': 'stop', 'extra': 1}, p.INVALID_REQUEST)):
            text = json.dumps(req).replace('1e+400', '1e400')
            await ws.send(text)
            r = await recv_json(ws)
            assert r['error']['code'] == code, (req, r)
        await ws.send(b'\x00\x01binary')
        r = await recv_json(ws)
        assert r['error']['code'] == p.INVALID_REQUEST and 'binary' in r['error']['message']
        r = await call(ws, 'st', 'status')
        assert r['result']['state'] == 'idle'
        assert mission.received == ['hold', 'stop', 'set_gait']
    run(body)


def test_telemetry_and_live_frames_reach_only_authenticated_browsers():
    async def body(station, server, mission):
        watcher = await connect(station)
        assert (await auth(watcher))['result']['authenticated']
        stranger = await Raw.open(station)
        got = {}
        for k in range(5):
            station.live.add_cpg(0.02 * k, ['LEG1', 'LEG2', 'LEG3', 'LEG4'], [0.1 * k, 0.2, -0.3, 0.4])
            station.live.add_refs(0.02 * k, ['claw1', 'claw2', 'claw3', 'claw4'], [0.0, 0.8 if k % 2 else 0.0, 0, 0])
        station.live.add_diagnostic(2, 'general_control: support', 'support point not found on LEG2', 1.0)
        station.push_now()
        server.on_status(json.dumps({'state': 'climbing', 'height_m': 0.12, 'stamp': 1.0}))
        while not {'live', 'diagnostics', 'telemetry'} <= set(got):
            m = json.loads(await asyncio.wait_for(watcher.recv(), 5))
            if 'stream' in m:
                got.setdefault(m['stream'], m['data'])
        live = got['live']
        assert [row[1] for row in live['cpg']] == [0.0, 0.1, 0.2, 0.3, 0.4]
        assert [bits for _, bits in live['gait']] == [0b1111, 0b1101, 0b1111, 0b1101, 0b1111]
        assert live['claws']['claw2']['stance'] is True
        assert got['diagnostics'][0]['level'] == 'ERROR'
        assert got['telemetry']['state'] in ('idle', 'climbing')
        with pytest.raises(asyncio.TimeoutError):           # nothing is pushed to it
            await stranger.read_frame(timeout=0.5)
        stranger.w.write(frame(b'{"id": 1, "command": "status"}'))
        f = await stranger.read_frame()
        assert json.loads(f[1])['error']['code'] == p.UNAUTHENTICATED  # and no stream frame before it
    run(body)


# ---- hostile browsers ---------------------------------------------------------------------------
def test_oversized_and_malformed_frames_close_that_connection_only():
    async def body(station, server, mission):
        good = await connect(station)
        assert (await auth(good))['result']['authenticated']
        cases = {
            'oversized text frame': frame(b'x' * 20000),
            'oversized announced length': frame(b'', opcode=1)[:1] + bytes([0x80 | 127]) + struct.pack('!Q', 1 << 40),
            'unmasked client frame': frame(b'{"id":1}', mask=False),
            'reserved bits set': frame(b'{"id":1}', rsv=0x40),
            'unknown opcode': frame(b'x', opcode=3),
            'invalid UTF-8 text': frame(b'\xff\xfe\xfd'),
            'fragmented control frame': frame(b'', opcode=9, fin=False),
        }
        codes = {}
        for name, data in cases.items():
            raw = await Raw.open(station)
            await raw.send(data)
            codes[name] = await raw.close_code()
        print('\nclose codes:', codes)
        assert codes['oversized text frame'] == 1009 and codes['oversized announced length'] == 1009
        assert codes['invalid UTF-8 text'] == 1007
        for name in ('unmasked client frame', 'reserved bits set', 'unknown opcode', 'fragmented control frame'):
            assert codes[name] == 1002, name
        # the station and the good browser are unaffected
        r = await call(good, 'p', 'ping')
        assert r['result']['pong'] is True
    run(body, max_frame_bytes=16384)


def test_too_many_browsers_and_squatters():
    async def body(station, server, mission):
        a, b = await connect(station), await connect(station)
        assert (await auth(a))['result'] and (await auth(b))['result']
        c = await connect(station)
        r = await recv_json(c)
        assert r['error']['code'] == p.TOO_MANY_CLIENTS
        # squatters waiting for auth: the oldest gives way, so a browser with the token gets in
        await a.close()
        for _ in range(400):                     # the station has let the closed browser go
            if sum(1 for br in station.browsers if br.authed) == 1:
                break
            await asyncio.sleep(0.01)
        assert sum(1 for br in station.browsers if br.authed) == 1
        squatters = [await Raw.open(station) for _ in range(3)]
        first = await squatters[0].texts(timeout=3)
        assert first and first[0]['error']['code'] == p.TOO_MANY_CLIENTS
        newcomer = await connect(station)
        assert (await auth(newcomer))['result']['authenticated']
        assert station.stats['pending_dropped'] >= 2
    run(body, max_clients=2, max_pending=2)


def test_auth_timeout_and_unreachable_communication():
    async def body(station, server, mission):
        raw = await Raw.open(station)
        texts = await raw.texts(timeout=5)
        assert texts and texts[-1]['error']['code'] == p.UNAUTHENTICATED and 'no auth within' in texts[-1]['error'][
            'message']
        station.config.comm_port = 1          # nothing listens there
        ws = await connect(station)
        r = await auth(ws)
        assert r['error']['code'] == p.UNAVAILABLE and 'not reachable' in r['error']['message']
    run(body, auth_timeout_s=0.5)


def test_a_browser_that_never_reads_is_cut_off_and_memory_stays_bounded():
    limit = 64 * 1024

    async def body(station, server, mission):
        reader = await connect(station)
        assert (await auth(reader))['result']['authenticated']
        sleeper = await Raw.open(station, rcvbuf=4096)
        await sleeper.send(frame(json.dumps({'id': 1, 'command': 'auth', 'args': {'token': TOKEN}}).encode()))
        for _ in range(100):
            if sum(1 for b in station.browsers if b.authed) == 2:
                break
            await asyncio.sleep(0.05)
        peak = 0
        received = 0
        names = ['LEG1', 'LEG2', 'LEG3', 'LEG4']
        for k in range(400):                     # ~12 kB frames, far more than the sleeper's limit
            for i in range(200):
                station.live.add_cpg(k + i / 200, names, [0.123456, -0.234567, 0.345678, -0.456789])
            station.push_now()
            peak = max([peak] + [b.queued for b in station.browsers])
            await asyncio.sleep(0.005)
            while True:
                try:
                    m = json.loads(await asyncio.wait_for(reader.recv(), 0.001))
                except asyncio.TimeoutError:
                    break
                received += m.get('stream') == 'live'
        while not station.stats['slow_dropped']:      # the pusher's check cuts it off after write_timeout_s
            await asyncio.sleep(0.05)
        print(f'\npeak queued per browser {peak} bytes (limit {limit}, cut-off 4x); frames dropped '
              f'{station.stats["frames_dropped"]}; reading browser got {received} live frames; stats '
              f'{dict(station.stats)}')
        assert station.stats['slow_dropped'] == 1
        assert peak <= 4 * limit + 20000
        for _ in range(200):                      # the cut-off connection's handler then ends and leaves
            if sum(1 for b in station.browsers if b.authed) == 1:
                break
            await asyncio.sleep(0.05)
        assert sum(1 for b in station.browsers if b.authed) == 1
        r = await call(reader, 'p', 'ping')
        assert r['result']['pong'] is True
    run(body, max_buffer_bytes=limit, write_timeout_s=0.5, limit_s=120)


# ---- the live frame itself --------------------------------------------------------------------------
def test_live_data_frames_and_diagnostics():
    live = LiveData(max_samples=10, diagnostics_kept=3)
    assert live.frame() is None
    for k in range(25):
        live.add_cpg(k * 0.02, ['LEG1', 'LEG2', 'LEG3', 'LEG4'], [k, float('nan'), 0, 0])
    f = live.frame()
    assert len(f['cpg']) == 10 and f['cpg'][-1][1] == 24 and f['cpg'][-1][2] is None
    assert live.frame()['cpg'] == []
    live.set_truth(1.0, 0.0, 0.0, 0.5)
    live.set_truth(2.0, 0.3, 0.4, 0.75)
    assert live.frame()['truth'] == {'t': 2.0, 'height_m': 0.25, 'moved_m': 0.5}
    for _ in range(3):
        live.add_diagnostic(1, 'a', 'slow', 0.0)           # an unchanged repeat is one entry
    live.add_diagnostic(0, 'a', 'ok', 1.0)
    live.add_diagnostic(1, 'a', 'slow', 2.0)               # back after OK: a new entry
    for k in range(5):
        live.add_diagnostic(2, f'n{k}', 'bad', 3.0)
    assert [d['name'] for d in live.diagnostics] == ['n2', 'n3', 'n4']
    assert len(live.take_diagnostics()) == 3 and live.take_diagnostics() == []


def test_memory_per_browser_is_bounded():
    """Python memory of the station (tracemalloc) with 8 authenticated browsers that read, against none."""
    import tracemalloc

    async def body(station, server, mission):
        names = ['LEG1', 'LEG2', 'LEG3', 'LEG4']

        async def frames(n, clients):
            for k in range(n):
                for i in range(10):          # a frame as the graph makes it: 50 Hz CPG at 10 frames/s, ~1.3 kB
                    station.live.add_cpg(k + i / 10, names, [0.1, -0.2, 0.3, -0.4])
                station.push_now()
                for ws in clients:
                    while True:
                        try:
                            await asyncio.wait_for(ws.recv(), 0.01)
                        except asyncio.TimeoutError:
                            break
        await frames(20, [])
        tracemalloc.start()
        base = tracemalloc.take_snapshot()
        clients = [await connect(station) for _ in range(8)]
        for ws in clients:
            assert (await auth(ws))['result']['authenticated']
        await frames(50, clients)
        grown = sum(s.size_diff for s in tracemalloc.take_snapshot().compare_to(base, 'filename'))
        tracemalloc.stop()
        per = grown / 8
        print(f'\nstation + test process Python memory: +{grown / 1024:.0f} KiB for 8 browsers '
              f'({per / 1024:.0f} KiB each, both ends of each connection and the TCP links included)')
        assert per < 1 << 20
    run(body)
