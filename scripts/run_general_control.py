"""Start general_control as a process, watch its CPG outputs live, then save and plot them."""

from __future__ import annotations

import argparse
import csv
import datetime
import os
import pathlib
import signal
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKG = 'kamanbare_general_control'
EXE = ROOT / 'ros2_ws' / 'install' / PKG / 'lib' / PKG / 'general_control'
CONFIG = ROOT / 'ros2_ws' / 'install' / PKG / 'share' / PKG / 'config' / 'general_control.yaml'


def bar(x, width=21, scale=0.4):
    pos = int(round((max(-scale, min(scale, x)) / scale) * (width // 2))) + width // 2
    return ''.join('|' if i == width // 2 else ('#' if i == pos else ' ') for i in range(width))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--duration', type=float, default=15.0, help='seconds to run (0: until Ctrl-C)')
    ap.add_argument('--out', type=pathlib.Path, help='run folder (default runs/<date-time>)')
    ap.add_argument('--namespace', default='/kamanbare')
    args = ap.parse_args()
    out = args.out or ROOT / 'runs' / datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    out.mkdir(parents=True, exist_ok=True)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    env = dict(os.environ)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    log = open(out / 'general_control.log', 'wb')
    proc = subprocess.Popen([str(EXE), '--ros-args', '-r', f'__ns:={args.namespace}', '--params-file', str(CONFIG)],
                            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
    print(f'[run] general_control started (pid {proc.pid}), namespace {args.namespace}; log {out}/general_control.log')
    rows = []
    stop = {'now': False}

    def on_signal(signum, frame):
        stop['now'] = True

    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = rclpy.create_node('run_viewer')
    node.create_subscription(JointState, f'{args.namespace}/cpg/output',
                             lambda m: rows.append([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                                                    *m.position]), 50)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    start = time.monotonic()
    tty = sys.stdout.isatty()
    last_print = 0.0
    try:
        while not stop['now']:
            ex.spin_once(timeout_sec=0.05)
            if proc.poll() is not None:
                print(f'[run] general_control exited with code {proc.returncode}; see its log', file=sys.stderr)
                break
            now = time.monotonic()
            if rows and now - last_print > (0.1 if tty else 1.0):
                last_print = now
                t0 = rows[0][0]
                h = rows[-1][1:]
                print(('\r' if tty else '') + f'[run] t {rows[-1][0] - t0:6.2f} s  ' + '  '.join(
                    f'H{k + 1} {h[k]:+.3f} {bar(h[k])}' for k in range(4)), end='' if tty else '\n', flush=True)
            if args.duration > 0 and now - start > args.duration:
                break
    finally:
        print()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        log.close()
    if len(rows) < 10:
        print('[run] no CPG output received', file=sys.stderr)
        return 1
    import numpy as np

    from kamanbare_general_control.analysis import analyse
    data = np.array(rows)
    data[:, 0] -= data[0, 0]
    with open(out / 'cpg_output.csv', 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['t', 'H1', 'H2', 'H3', 'H4'])
        w.writerows(data.tolist())
    result = analyse(data[:, 0], data[:, 1:])
    print(result.summary())
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(10, 4))
    for k in (0, 3, 1, 2):
        ax.plot(data[:, 0], data[:, 1 + k], label=f'H{k + 1} (LEG{k + 1})')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('H')
    ax.set_title('CPG outputs received from general_control (cpg/output)')
    ax.grid(alpha=0.3)
    ax.legend(ncol=4, fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'cpg_output.png', dpi=110)
    print(f'[run] wrote {out}/cpg_output.csv and cpg_output.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
