"""communication + mission_control + environmental_inspection as real processes, driven over TCP."""

import importlib.util
import json
import pathlib
import socket
import subprocess
import sys
import time

from kamanbare_testing import child_env, executable, wait_for

ROOT = pathlib.Path(__file__).resolve().parents[4]          # the repository: scripts/base_station

_spec = importlib.util.spec_from_file_location('robot_stub', pathlib.Path(__file__).with_name('robot_stub.py'))
stub = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(stub)

TOKEN = 'secret-test-token-4f2a9c'
BASE_STATION = ROOT / 'scripts' / 'base_station'


class Client:
    def __init__(self, port, token=TOKEN, timeout=10.0):
        self.sock = socket.create_connection(('127.0.0.1', port), timeout=timeout)
        self.buf = b''
        self.pushes = []
        self.n = 0
        if token is not None:
            rep = self.call('auth', token=token)
            assert rep.get('result', {}).get('authenticated'), rep

    def send(self, command, rid=None, **args):
        if rid is None:
            self.n += 1
            rid = f'r{self.n}'
        self.sock.sendall((json.dumps({'id': rid, 'command': command, 'args': args}) + '\n').encode())
        return rid

    def read(self):
        while b'\n' not in self.buf:
            data = self.sock.recv(1 << 16)
            if not data:
                return None
            self.buf += data
        line, self.buf = self.buf.split(b'\n', 1)
        return json.loads(line)

    def call(self, command, **args):
        rid = self.send(command, **args)
        while True:
            msg = self.read()
            if msg is None or msg.get('id') in (rid, None) and 'stream' not in msg:
                return msg
            if 'stream' in msg:
                self.pushes.append(msg)

    def wait_push(self, pred, timeout, what):
        deadline = time.monotonic() + timeout
        for m in self.pushes:
            if pred(m):
                return m
        while time.monotonic() < deadline:
            msg = self.read()
            if msg is not None and 'stream' in msg:
                self.pushes.append(msg)
                if pred(msg):
                    return msg
        raise AssertionError(f'timed out waiting for {what}; last pushes {self.pushes[-2:]}')


def read_port(path, proc, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().strip():
            return int(path.read_text())
        assert proc.proc.poll() is None, proc.output()
        time.sleep(0.05)
    raise AssertionError('communication did not write its port file')


def base_station(port, token_file, *args):
    return subprocess.run([sys.executable, str(BASE_STATION), '--port', str(port), '--token-file', str(token_file),
                           *args], capture_output=True, text=True, timeout=30, env=child_env())


def test_mission_over_tcp_wrong_token_and_flood(launch, ros, tmp_path):
    token_file = tmp_path / 'token'
    token_file.write_text(TOKEN + '\n')
    port_file = tmp_path / 'port'
    comm = launch(executable('kamanbare_mission', 'communication') + [
        '--ros-args', '-p', 'port:=0', '-p', f'port_file:={port_file}', '-p', f'token_file:={token_file}'])
    mission = launch(executable('kamanbare_mission', 'mission_control') + [
        '--ros-args', '-p', 'speed_mps:=0.1', '-p', 'startup_grace_s:=10.0', '-p', 'silence_timeout_s:=1.0',
        '-p', 'rate_hz:=20.0'])
    inspection = launch(executable('kamanbare_mission', 'environmental_inspection') + [
        '--ros-args', '-p', 'sample_period_s:=0.0', '-p', 'sample_every_m:=0.0'])
    robot = stub.FakeRobot(ros.node)
    stub.Sensors(ros.node)
    port = read_port(port_file, comm)
    with stub.Spinner(ros):
        # a wrong token: refused, closed after three failures
        bad = Client(port, token=None)
        for i in range(3):
            rep = bad.call('auth', token=f'guess-{i}')
            assert rep['error']['code'] == 'unauthorized'
        assert bad.read() is None
        # the right one: wait until Mission Control is reachable through the server
        c = Client(port)
        deadline = time.monotonic() + 20
        while not (c.call('ping')['result']['mission_control'] and 'result' in c.call('status')):
            assert time.monotonic() < deadline, 'mission_control never reachable'
            time.sleep(0.2)
        assert c.call('subscribe', streams=['telemetry', 'inspection'])['result']['streams'] == \
            ['inspection', 'telemetry']
        rep = c.call('climb_to', height=0.3)
        assert rep['result']['accepted'], rep
        m = c.wait_push(lambda m: m['stream'] == 'telemetry' and m['data']['state'] == 'holding', 20, 'holding')
        assert 'reached 0.3' in m['data']['reason'] and abs(m['data']['height_m'] - 0.3) < 0.05
        rep = c.call('climb_to', height='high')
        assert rep['error']['code'] == 'invalid_args'
        # inspect: the sample comes back on the inspection stream, tagged with the height
        deadline = time.monotonic() + 10
        while 'result' not in (rep := c.call('inspect')):
            assert 'not available' in rep['error']['message'] and time.monotonic() < deadline, rep
            time.sleep(0.3)
        s = c.wait_push(lambda m: m['stream'] == 'inspection', 10, 'inspection sample')['data']
        assert s['trigger'] == 'request' and abs(s['height_m'] - 0.3) < 0.05 and s['valid']
        assert abs(s['temperature_c'] - 21.0) < 0.5 and s['mission_state'] == 'inspecting'
        c.wait_push(lambda m: m['stream'] == 'telemetry' and m['data']['state'] == 'holding'
                    and 'inspection done' in m['data']['reason'], 10, 'back to holding')
        # the base-station client
        r = base_station(port, token_file, 'status', '--brief')
        assert r.returncode == 0 and 'holding' in r.stdout, r.stderr
        r = base_station(port, token_file, 'inspections')
        assert r.returncode == 0 and 'temperature_c' in r.stdout.splitlines()[0] and len(r.stdout.splitlines()) >= 2
        r = base_station(port, token_file, 'descend', '5')
        assert r.returncode == 1 and 'refused' in r.stderr and 'not below' in r.stderr
        r = base_station(port, token_file, 'watch', '--duration', '1.5')
        assert r.returncode == 0 and 'holding' in r.stdout
        # the flood: 1000 pipelined requests, half through Mission Control; cmd_vel keeps its rate
        t0 = ros.node.get_clock().now().nanoseconds
        time.sleep(2.0)                                   # the rate before the flood, over 2 s
        before = len(robot.speeds_since(t0)) / 2.0
        t1 = ros.node.get_clock().now().nanoseconds
        start = time.monotonic()
        payload = b''.join((json.dumps({'id': i, 'command': 'set_gait' if i % 2 else 'status',
                                        'args': {'gait': 'walk', 'speed': 0.1} if i % 2 else {}}) + '\n').encode()
                           for i in range(1000))
        c.sock.sendall(payload)
        answers = {}
        while len(answers) < 1000:
            msg = c.read()
            assert msg is not None
            if 'stream' not in msg:
                answers[msg['id']] = msg
        elapsed = time.monotonic() - start
        assert sorted(answers) == list(range(1000))
        errors = [a for a in answers.values() if 'error' in a]
        assert not errors, errors[:3]
        # cmd_vel messages received in the flood window (+0.2 s for the receipt lag of this busy process),
        # counted once the test's spin thread has caught up (a cmd_vel received after the window)
        window = elapsed + 0.2
        wait_for(lambda: robot.cmd and robot.cmd[-1][0] > t1 + window * 1e9, 20,
                 'a cmd_vel received after the flood window')
        during = len([1 for t, _ in robot.cmd if t1 <= t <= t1 + window * 1e9]) / window
        assert before > 15 and during > 0.75 * before, (before, during, elapsed)
        print(f'flood: 1000 requests in {elapsed:.3f} s; cmd_vel {before:.1f} Hz before, {during:.1f} Hz during')
        # down again, then a clean shutdown
        assert c.call('descend')['result']['state'] == 'descending'
        c.wait_push(lambda m: m['stream'] == 'telemetry' and m['data']['state'] == 'idle', 20, 'on the ground')
    assert TOKEN not in comm.output()
    for proc in (comm, mission, inspection):
        assert proc.stop() == 0, proc.output()[-2000:]
