"""Benchmark of the Communication server on loopback: requests per second and reply latency.

Starts ``communication`` and ``mission_control`` from the colcon install (own ROS domain, localhost
discovery), and, as the baseline in the same run, a bare asyncio NDJSON echo server (json.loads +
json.dumps per line: no authentication, validation, limits or ROS). One Python client measures:

* latency: sequential request -> reply on one connection (p50, p99 over the samples);
* throughput: one connection pipelining a window of requests.

Each figure is the median over BENCH_ROUNDS rounds (3): the 2-core machine is shared, and single
runs under load vary by a factor of two or more; every round is printed as well.

Two request kinds: ``status`` (answered by Communication from Mission Control's latched status)
and ``set_gait`` with the current gait (validated by Communication, then a full round trip
through ROS to Mission Control and back). Rows are printed as ``BENCH {json}`` (scripts/benchtable.py).
Run: ``scripts/bench bench_comm`` (or ``python ros2_ws/src/kamanbare_mission/bench/bench_comm.py``).
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[4]
LIB = ROOT / 'ros2_ws' / 'install' / 'kamanbare_mission' / 'lib' / 'kamanbare_mission'
TOKEN = 'bench-token-0123456789'
LAT_N = int(os.environ.get('BENCH_LAT_N', '2000'))
TPUT_N = int(os.environ.get('BENCH_TPUT_N', '10000'))
WINDOW = 32
ROUNDS = int(os.environ.get('BENCH_ROUNDS', '3'))   # each figure is the median over the rounds

ECHO_SERVER = r'''
import asyncio, json, sys
async def handle(r, w):
    try:
        while True:
            line = await r.readline()
            if not line:
                break
            req = json.loads(line)
            w.write(json.dumps({"id": req.get("id"), "result": {"echo": req.get("command")}}).encode() + b"\n")
            if w.transport.get_write_buffer_size() > 1 << 20:
                await w.drain()
    except Exception:
        pass
    finally:
        w.close()
async def main():
    s = await asyncio.start_server(handle, "127.0.0.1", 0)
    print(s.sockets[0].getsockname()[1], flush=True)
    await s.serve_forever()
asyncio.run(main())
'''


class Client:
    def __init__(self, port, token=TOKEN):
        self.sock = socket.create_connection(('127.0.0.1', port), timeout=30)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = b''
        if token:
            rep = self.call(0, 'auth', {'token': token})
            assert 'result' in rep, rep

    def read(self):
        while b'\n' not in self.buf:
            data = self.sock.recv(1 << 16)
            if not data:
                raise ConnectionError('closed')
            self.buf += data
        line, self.buf = self.buf.split(b'\n', 1)
        return json.loads(line)

    def read_reply(self):
        while True:
            msg = self.read()
            if 'stream' not in msg:
                return msg

    def call(self, rid, command, args=None):
        self.sock.sendall(json.dumps({'id': rid, 'command': command, 'args': args or {}}).encode() + b'\n')
        return self.read_reply()


def latency(port, command, args, n, token=TOKEN):
    c = Client(port, token)
    for i in range(50):                              # warm-up
        c.call(i, command, args)
    samples = []
    for i in range(n):
        t = time.perf_counter()
        rep = c.call(i, command, args)
        samples.append(time.perf_counter() - t)
        assert rep.get('id') == i and 'result' in rep, rep
    c.sock.close()
    samples.sort()
    return samples[len(samples) // 2] * 1e3, samples[min(len(samples) - 1, int(0.99 * len(samples)))] * 1e3


def throughput(port, command, args, n, token=TOKEN):
    c = Client(port, token)
    line = lambda i: json.dumps({'id': i, 'command': command, 'args': args}).encode() + b'\n'
    t = time.perf_counter()
    sent = got = 0
    while got < n:
        batch = min(WINDOW - (sent - got), n - sent)
        if batch > 0:
            c.sock.sendall(b''.join(line(sent + k) for k in range(batch)))
            sent += batch
        rep = c.read_reply()
        assert 'result' in rep, rep
        got += 1
    dt = time.perf_counter() - t
    c.sock.close()
    return n / dt


def wait_port(proc, path=None, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path is not None and path.exists() and path.read_text().strip():
            return int(path.read_text())
        if proc.poll() is not None:
            raise RuntimeError(f'{proc.args[0]} exited with {proc.returncode}')
        time.sleep(0.05)
    raise RuntimeError('no port')


def cpu_seconds(pid):
    try:
        fields = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return float('nan')


def stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def row(figure, value, unit, baseline, baseline_name, better, target, met):
    ratio = None
    if baseline:
        ratio = value / baseline if better == 'higher' else baseline / value
    print('BENCH ' + json.dumps({'figure': figure, 'value': round(value, 4), 'unit': unit,
                                 'baseline': None if baseline is None else round(baseline, 4),
                                 'baseline_name': baseline_name, 'ratio': None if ratio is None else round(ratio, 3),
                                 'target': target, 'met': met}), flush=True)


def main():
    if not (LIB / 'communication').exists():
        print(f'{LIB} missing: run scripts/setup', file=sys.stderr)
        return 1
    env = dict(os.environ)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['KAMANBARE_TOKEN'] = TOKEN
    cm = None
    try:
        import domain_coordinator
        cm = domain_coordinator.domain_id()
        env['ROS_DOMAIN_ID'] = str(cm.__enter__())
    except ImportError:
        env['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)
    procs = []
    tmp = pathlib.Path(tempfile.mkdtemp(prefix='bench_comm_'))
    try:
        port_file = tmp / 'port'
        logs = [open(tmp / f'{n}.log', 'wb') for n in ('communication', 'mission_control', 'echo')]
        comm = subprocess.Popen([str(LIB / 'communication'), '--ros-args', '-p', 'port:=0', '-p',
                                 f'port_file:={port_file}', '-p', 'max_inflight:=256'],
                                env=env, stdout=logs[0], stderr=subprocess.STDOUT)
        procs.append(comm)
        mission = subprocess.Popen([str(LIB / 'mission_control'), '--ros-args', '-p', 'startup_grace_s:=600.0'],
                                   env=env, stdout=logs[1], stderr=subprocess.STDOUT)
        procs.append(mission)
        echo = subprocess.Popen([sys.executable, '-c', ECHO_SERVER], stdout=subprocess.PIPE, stderr=logs[2], env=env)
        procs.append(echo)
        echo_port = int(echo.stdout.readline())
        port = wait_port(comm, port_file)
        c = Client(port)
        deadline = time.monotonic() + 30
        while not ('result' in c.call(1, 'status') and c.call(2, 'ping')['result']['mission_control']):
            if time.monotonic() > deadline:
                raise RuntimeError('mission_control not reachable through communication')
            time.sleep(0.2)
        gait = {'gait': 'walk', 'speed': 0.02}
        assert 'result' in c.call(3, 'set_gait', gait), 'set_gait refused'
        c.sock.close()
        load = os.getloadavg()[0]
        print(f'machine: {os.cpu_count()} cores, load average {load:.1f} at start; latency over {LAT_N} sequential '
              f'requests, throughput over {TPUT_N} pipelined (window {WINDOW}); median of {ROUNDS} rounds')
        base_name = 'bare asyncio NDJSON echo'
        kinds = (('status', 'status', {}), ('set_gait via Mission Control', 'set_gait', gait))
        results = {label: [] for label, _, _ in kinds}
        baseline = []
        for _ in range(ROUNDS):
            baseline.append(latency(echo_port, 'status', {}, LAT_N, token=None)
                            + (throughput(echo_port, 'status', {}, TPUT_N, token=None),))
            for label, command, args in kinds:
                cpu0 = [cpu_seconds(p.pid) for p in (comm, mission)]
                t0 = time.perf_counter()
                tput = throughput(port, command, args, TPUT_N if command == 'status' else TPUT_N // 2)
                wall = time.perf_counter() - t0
                cpu = [(cpu_seconds(p.pid) - c0) / wall for p, c0 in zip((comm, mission), cpu0)]
                p50, p99 = latency(port, command, args, LAT_N if command == 'status' else LAT_N // 2)
                results[label].append((p50, p99, tput))
                print(f'{label}: {tput:.0f} req/s (communication {cpu[0]:.0%}, mission_control {cpu[1]:.0%} '
                      f'of a core), p50 {p50:.3f} ms, p99 {p99:.3f} ms')
        med = lambda rows, i: statistics.median(r[i] for r in rows)
        b50, b99, b_tput = med(baseline, 0), med(baseline, 1), med(baseline, 2)
        print(f'baseline ({base_name}): {b_tput:.0f} req/s, p50 {b50:.3f} ms, p99 {b99:.3f} ms')
        for label, rows in results.items():
            p50, p99, tput = med(rows, 0), med(rows, 1), med(rows, 2)
            row(f'{label}: throughput', tput, 'req/s', b_tput, base_name, 'higher', '>= 1000 req/s', tput >= 1000)
            row(f'{label}: latency p50', p50, 'ms', b50, base_name, 'lower', None, None)
            row(f'{label}: latency p99', p99, 'ms', b99, base_name, 'lower', 'p99 < 10 ms', p99 < 10.0)
        return 0
    finally:
        for p in reversed(procs):
            stop(p)
        if cm is not None:
            with contextlib.suppress(Exception):
                cm.__exit__(None, None, None)


if __name__ == '__main__':
    sys.exit(main())
