"""kamanbare-bag benchmark: record throughput with zero drops, recorder CPU, replay timing error.

Runs real processes on a private ROS domain (localhost discovery):
* record: the test talker publishes 16-channel JointState messages (pre-serialized CDR) at 5 kHz,
  at 25 kHz and as fast as it can; ``bag record`` records them; the bag is read back and counted.
  Figures: recorded msgs/s and MB/s over the recording span, messages lost, recorder CPU (% of one
  core, from /proc over the recorder's lifetime while the flood runs).
* baseline in the same run: the pure-Python ``mcap_ros2.writer.Writer`` encoding the same messages
  (from Python objects) into an MCAP file, in-process, no ROS at all — the recorder must beat a
  writer that does not even have to receive anything.
* replay: a bag of 3000 JointState messages at 1 kHz (plus 200 Hz bursts) played by ``bag play``
  into a subscriber process; timing error = receive time (DDS receive timestamp) minus the ideal
  schedule, after removing the median latency; p50/p99 of |error|.
Prints 'BENCH {json}' rows (scripts/benchtable.py).
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
PKG = HERE.parent
ROOT = PKG.parents[2]
TALKER = [sys.executable, str(PKG / 'test' / 'talker.py')]
BAG = [str(ROOT / 'ros2_ws' / 'install' / 'kamanbare_bag' / 'lib' / 'kamanbare_bag' / 'kamanbare-bag')]

sys.path.insert(0, str(PKG / 'test'))
from talker import NAMES, serialized_joint_states  # noqa: E402

from kamanbare_bag import bagformat as bf  # noqa: E402


def row(**kw):
    print('BENCH ' + json.dumps(kw), flush=True)


def env():
    e = dict(os.environ)
    e.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    e['PYTHONUNBUFFERED'] = '1'
    return e


def cpu_seconds(pid) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        f = fh.read().rsplit(')', 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')


def wait_output(path, text, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in pathlib.Path(path).read_text(errors='replace'):
            return
        time.sleep(0.02)
    raise RuntimeError(f'timed out waiting for {text!r} in {path}:\n{pathlib.Path(path).read_text()[-2000:]}')


def stop(proc, timeout=20):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def record_run(tmp, name, count, rate, extra=(), depth=1000):
    bag = os.path.join(tmp, name)
    rlog, tlog = os.path.join(tmp, name + '-rec.log'), os.path.join(tmp, name + '-talk.log')
    rec = subprocess.Popen(BAG + ['record', '/js', '-o', bag, *extra], stdout=open(rlog, 'w'),
                           stderr=subprocess.STDOUT, env=env())
    try:
        wait_output(rlog, 'Recording to', 60)
        talk = subprocess.Popen(TALKER + ['--serialized', '--count', str(count), '--rate', str(rate),
                                          '--depth', str(depth)],
                                stdout=open(tlog, 'w'), stderr=subprocess.STDOUT, env=env())
        wait_output(tlog, 'START', 60)
        c0, t0 = cpu_seconds(rec.pid), time.perf_counter()
        wait_output(tlog, 'PUBLISHED', 600)
        # let the recorder catch up: wait until its CPU use goes quiet
        last = cpu_seconds(rec.pid)
        while True:
            time.sleep(0.3)
            now = cpu_seconds(rec.pid)
            if now - last < 0.03:
                break
            last = now
        c1, t1 = now, time.perf_counter()
        stop(talk)
    finally:
        stop(rec)
    published = int(pathlib.Path(tlog).read_text().split('PUBLISHED /js ')[1].split()[0])
    pub_time = float(pathlib.Path(tlog).read_text().split(' in ')[1].split()[0])
    reader = bf.BagReader(bag)
    times = []
    nbytes = 0
    seen = set()
    for _topic, data, log_t, _p in reader.messages():
        times.append(log_t)
        nbytes += len(data)
        seen.add(data[4:8])  # header.stamp.sec = the message index
    span = (max(times) - min(times)) / 1e9 if len(times) > 1 else float('nan')
    shutil.rmtree(bag, ignore_errors=True)
    return {'published': published, 'pub_rate': published / pub_time, 'recorded': len(times),
            'unique': len(seen), 'rate': len(times) / span, 'mbps': nbytes / span / 1e6,
            'cpu': 100 * (c1 - c0) / (t1 - t0), 'size': nbytes / max(1, len(times))}


def baseline_mcap_ros2(n=20000):
    """mcap_ros2's pure-Python writer encoding the same JointState messages from Python objects."""
    from mcap_ros2.writer import Writer
    defs = bf.MsgDefinitions()
    msgs = [{'header': {'stamp': {'sec': i, 'nanosec': i}, 'frame_id': 'base_link'}, 'name': NAMES,
             'position': [float(i)] + [0.5] * 15, 'velocity': [1.0] * 16, 'effort': [-0.25] * 16}
            for i in range(n)]
    out = io.BytesIO()
    w = Writer(out)
    schema = w.register_msgdef('sensor_msgs/msg/JointState', defs.full_text('sensor_msgs/msg/JointState'))
    t0 = time.perf_counter()
    for i, m in enumerate(msgs):
        w.write_message('/js', schema, m, log_time=i, publish_time=i)
    w.finish()
    return n / (time.perf_counter() - t0)


def mcap_lib_in_process(n=100000):
    """The mcap library's Writer with the same raw CDR bytes (what the recorder used first)."""
    from mcap.writer import Writer
    data = serialized_joint_states(1000)
    out = io.BytesIO()
    w = Writer(out)
    w.start('ros2')
    cid = w.register_channel('/js', 'cdr', w.register_schema('sensor_msgs/msg/JointState', 'ros2msg', b''))
    t0 = time.perf_counter()
    for i in range(n):
        w.add_message(cid, i, data[i % 1000], i)
    w.finish()
    return n / (time.perf_counter() - t0)


def ours_in_process(n=100000):
    data = serialized_joint_states(1000)
    tmp = tempfile.mkdtemp()
    try:
        w = bf.BagWriter(os.path.join(tmp, 'b'))
        tid = w.add_topic('/js', 'sensor_msgs/msg/JointState', None, [])
        t0 = time.perf_counter()
        for i in range(n):
            w.write(tid, data[i % 1000], i, i)
        w.close()
        return n / (time.perf_counter() - t0)
    finally:
        shutil.rmtree(tmp)


SUBSCRIBER = r'''
import signal, sys, rclpy
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
node = rclpy.create_node('bench_sub')
got = []
node.create_subscription(JointState, '/js', lambda m, i: got.append(i['received_timestamp']), QoSProfile(depth=1000),
                         raw=True)
print('READY', flush=True)
n = int(sys.argv[2])
while len(got) < n and not stop:
    rclpy.spin_once(node, timeout_sec=0.1)
open(sys.argv[1], 'w').write('\n'.join(map(str, got)))
print('DONE', len(got), flush=True)
'''


def replay_run(tmp, extra=()):
    bag = os.path.join(tmp, 'replay')
    data = serialized_joint_states(3000)
    w = bf.BagWriter(bag)
    defs = bf.MsgDefinitions()
    tid = w.add_topic('/js', 'sensor_msgs/msg/JointState', defs.full_text('sensor_msgs/msg/JointState'),
                      [bf.qos_profile(depth=1000)])
    t0 = 1_700_000_000_000_000_000
    sched = []
    t = 0
    for i in range(3000):
        t += 1_000_000 if (i // 500) % 2 == 0 else 5_000_000   # 1 kHz and 200 Hz stretches
        sched.append(t)
        w.write(tid, data[i], t0 + t)
    w.close()
    out = os.path.join(tmp, 'recv.txt')
    slog, plog = os.path.join(tmp, 'sub.log'), os.path.join(tmp, 'play.log')
    sub = subprocess.Popen([sys.executable, '-c', SUBSCRIBER, out, '3000'], stdout=open(slog, 'w'),
                           stderr=subprocess.STDOUT, env=env())
    try:
        wait_output(slog, 'READY', 60)
        play = subprocess.Popen(BAG + ['play', bag, '--wait-for-subscribers', '30', '--delay', '0.5', *extra],
                                stdout=open(plog, 'w'), stderr=subprocess.STDOUT, env=env())
        play.wait(120)
        wait_output(slog, 'DONE', 30)
    finally:
        stop(sub)
    recv = np.array([int(x) for x in pathlib.Path(out).read_text().split()], dtype=np.int64)
    if len(recv) != 3000:
        raise RuntimeError(f'subscriber got {len(recv)} of 3000 replayed messages')
    err = ((recv - recv[0]) - (np.array(sched) - sched[0])) / 1e6
    err = np.abs(err - np.median(err))
    player_line = [ln for ln in pathlib.Path(plog).read_text().splitlines() if ln.startswith('Played')]
    return float(np.percentile(err, 50)), float(np.percentile(err, 99)), float(err.max()), player_line


def main():
    import domain_coordinator
    print(f'load average before: {os.getloadavg()[0]:.2f} (2-core machines are shared: figures vary with it)',
          flush=True)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with domain_coordinator.domain_id() as domain:
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        tmp = tempfile.mkdtemp(prefix='bench_bag_')
        try:
            base = baseline_mcap_ros2()
            ours = ours_in_process()
            lib = mcap_lib_in_process()
            row(figure='bag writer, in-process (raw CDR, 1 MiB chunks)', value=round(ours), unit='msgs/s',
                baseline=round(base), baseline_name='mcap_ros2 Writer encoding JointState', ratio=round(ours / base, 2),
                target=None, met=None)
            row(figure='bag writer, in-process, vs the mcap library Writer on the same bytes', value=round(ours),
                unit='msgs/s', baseline=round(lib), baseline_name='mcap.writer.Writer (raw CDR)',
                ratio=round(ours / lib, 2))
            for label, count, rate in (('5 kHz', 25000, 5000), ('25 kHz', 75000, 25000), ('max rate', 100000, 0)):
                r = record_run(tmp, label.replace(' ', ''), count, rate)
                lost = r['published'] - r['unique']
                print(f'{label}: published {r["published"]} at {r["pub_rate"]:.0f}/s, recorded {r["recorded"]} '
                      f'({r["unique"]} distinct), {r["size"]:.0f} B/msg, recorder CPU {r["cpu"]:.0f}%', flush=True)
                ok = lost == 0 and r['recorded'] == r['published']
                row(figure=f'record JointState flood {label} (published {r["pub_rate"]:.0f}/s)',
                    value=round(r['rate']), unit='msgs/s', baseline=round(base),
                    baseline_name='mcap_ros2 Writer encoding JointState', ratio=round(r['rate'] / base, 2),
                    target='>= 20000 msgs/s, 0 lost' if rate != 5000 else '5000 msgs/s, 0 lost',
                    met=ok and (r['rate'] >= 20000 or rate == 5000))
                row(figure=f'record flood {label}: messages lost', value=lost, unit='msgs', target='0', met=lost == 0)
                row(figure=f'record flood {label}: throughput', value=round(r['mbps'], 2), unit='MB/s')
                row(figure=f'record flood {label}: recorder CPU', value=round(r['cpu']), unit='% of a core')
            p50, p99, mx, line = replay_run(tmp)
            print('player:', *line, flush=True)
            row(figure='replay timing error p50 (1 kHz / 200 Hz JointState, at the subscriber)', value=round(p50, 3),
                unit='ms')
            row(figure='replay timing error p99', value=round(p99, 3), unit='ms', target='p99 < 2 ms', met=p99 < 2.0)
            row(figure='replay timing error max', value=round(mx, 3), unit='ms')
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
            print(f'load average after: {os.getloadavg()[0]:.2f}', flush=True)


if __name__ == '__main__':
    main()
