"""Runner benchmark: the whole graph's speed against the three core nodes alone, start-up and stop.

* baseline: sim + actuators_control + general_control (the closed loop of tests/test_walk.py) in
  lockstep as fast as possible, walking at 0.1 m/s commanded for 15 s of sim time; figure: its
  real-time factor (sim seconds per wall second, from ground_truth/odom stamps).
* the runner's full graph (all seven processes, recorder included) running the walk scenario;
  figure: its real-time factor over the mission, from summary.json (mission sim time over the
  mission's wall time). Ratio full / core (1.0 = the four extra
  processes cost nothing).
* the default scenario (the graph file's, ``wall``) for the same sim time as processes and composed (``--composed``);
  figures: their real-time factors against real time, and CPU per process;
* start-up: wall seconds from the runner's start to every node ready; stop: SIGTERM to every
  process gone (from the runner's own "stopped in" line); the report from the bag: wall seconds.

Prints 'BENCH {json}' rows (scripts/benchtable.py).
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[4]
INSTALL = ROOT / 'ros2_ws' / 'install'
NS = '/kamanbare'
SIM_SECONDS = 15.0


def row(**kw):
    print('BENCH ' + json.dumps(kw), flush=True)


def env():
    e = dict(os.environ)
    e.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    e['PYTHONUNBUFFERED'] = '1'
    e['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return e


def exe(pkg, name):
    return [str(INSTALL / pkg / 'lib' / pkg / name)]


def core_graph_rtf(tmp) -> float:
    """Real-time factor of the three core nodes walking (the baseline)."""
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    ros = ['--ros-args', '-r', f'__ns:={NS}']
    procs = []
    for cmd in (exe('kamanbare_sim', 'sim') + ros + ['-p', 'lockstep:=true', '-p', 'real_time_factor:=0.0',
                                                    '-p', 'lockstep_timeout:=2.0', '-p', 'clock_rate:=100.0'],
                exe('kamanbare_actuators', 'actuators_control') + ros + ['-p', 'use_sim_time:=true',
                                                                         '-p', 'lockstep:=true'],
                exe('kamanbare_general_control', 'general_control') + ros + [
                    '-p', 'use_sim_time:=true', '-p', 'stand_until_cmd_vel:=true', '-p', 'lockstep:=true',
                    '-p', 'output_rate:=50.0', '-p', 'diagnostics_period:=0.25']):
        procs.append(subprocess.Popen(cmd, stdout=open(os.path.join(tmp, f'core{len(procs)}.log'), 'wb'),
                                      stderr=subprocess.STDOUT, env=env()))
    rclpy.init()
    node = rclpy.create_node('bench_runner_probe')
    stamps = []
    node.create_subscription(Odometry, f'{NS}/ground_truth/odom',
                             lambda m: stamps.append((time.monotonic(), m.header.stamp.sec + m.header.stamp.nanosec
                                                      * 1e-9)), qos_profile_sensor_data)
    refs = []
    from sensor_msgs.msg import JointState
    node.create_subscription(JointState, f'{NS}/joint_references', refs.append, qos_profile_sensor_data)
    cmd = node.create_publisher(Twist, f'{NS}/cmd_vel', 10)
    try:
        deadline = time.monotonic() + 120
        while not (refs and stamps and cmd.get_subscription_count()) and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        t = Twist()
        t.linear.x = 0.1
        cmd.publish(t)
        w0, s0 = stamps[-1]
        while stamps[-1][1] - s0 < SIM_SECONDS and time.monotonic() < deadline + 240:
            rclpy.spin_once(node, timeout_sec=0.05)
        w1, s1 = stamps[-1]
        return (s1 - s0) / (w1 - w0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def full_graph(tmp, scenario='walk', extra=(), tag='run') -> dict:
    out = pathlib.Path(tmp) / tag
    t0 = time.monotonic()
    log = open(os.path.join(tmp, f'{tag}.log'), 'w+')
    values = ['--set', 'distance=10'] if scenario == 'walk' else []
    p = subprocess.Popen([sys.executable, '-m', 'kamanbare_evaluation.runner', '--scenario', scenario, '--duration',
                          f'{SIM_SECONDS:g}', '--set', 'comm_port=0', *values, '--out', str(out),
                          '--quiet', *extra], stdout=log, stderr=subprocess.STDOUT, env=env())
    ready = stopping = stopped = None
    while p.poll() is None:
        time.sleep(0.1)
        log.seek(0)
        text = log.read()
        if ready is None and 'every node is ready' in text:
            ready = time.monotonic()
        if stopping is None and '[run] stopping' in text:
            stopping = time.monotonic()
        if stopped is None and 'all processes stopped in' in text:
            stopped = time.monotonic()
    log.seek(0)
    text = log.read()
    m = re.search(r'all processes stopped in ([\d.]+) s', text)
    summary = json.loads((out / 'summary.json').read_text())
    return {'cpu': summary['processes']['cpu_s'], 'wall': summary.get('mission_wall_time_s'),
            'ready_s': summary['wall_time_s'] if ready is None else ready - t0,
            'rtf': summary.get('real_time_factor') or summary['mission_sim_time_s'] / (stopping - ready),
            'stop_s': float(m.group(1)) if m else None,
            'report_s': time.monotonic() - stopped if stopped else None}


def main():
    from domain_coordinator import domain_id

    from kamanbare_bringup import graph as gr
    scenario = gr.load_graph().get('default_scenario') or 'wall'
    with tempfile.TemporaryDirectory() as tmp, domain_id() as dom:
        os.environ['ROS_DOMAIN_ID'] = str(dom)
        print('load average at the start: ' + ', '.join(f'{x:.2f}' for x in os.getloadavg()))
        core = core_graph_rtf(tmp)
        full = full_graph(tmp)
        default = full_graph(tmp, scenario, tag=scenario)
        composed = full_graph(tmp, scenario, ['--composed'], tag=f'{scenario}-composed')
    load = os.getloadavg()[0]
    print(f'load average at the end: {load:.1f} on {os.cpu_count()} cores (other work skews the figures)')
    for name, r in (('walk', full), (f'{scenario} (default)', default), (f'{scenario}, composed', composed)):
        wall = r['wall'] or 1.0
        print(f'{name}: {r["rtf"]:.2f}x real time; CPU cores per process over the run (start-up included): '
              + ', '.join(f'{k} {v / wall:.2f}' for k, v in r['cpu'].items()))
    row(figure=f'full default graph ({scenario}, {SIM_SECONDS:g} s, 7 processes, recording) real-time factor',
        value=round(default['rtf'], 3), unit='sim s / wall s', baseline=1.0, baseline_name='real time',
        ratio=round(default['rtf'], 3), target='>= 2x', met=default['rtf'] >= 2.0)
    row(figure=f'composed mode ({scenario}, {SIM_SECONDS:g} s, one process + recorder) real-time factor',
        value=round(composed['rtf'], 3), unit='sim s / wall s', baseline=round(default['rtf'], 3),
        baseline_name='the same graph as processes', ratio=round(composed['rtf'] / default['rtf'], 3),
        target='>= 3x real time', met=composed['rtf'] >= 3.0)
    row(figure='full graph (7 processes, recording) real-time factor, walk, lockstep', value=round(full['rtf'], 3),
        unit='sim s / wall s', baseline=round(core, 3), baseline_name='sim + actuators + general_control alone',
        ratio=round(full['rtf'] / core, 3), target='>= 0.5 of the core graph', met=full['rtf'] / core >= 0.5)
    row(figure='runner start-up to every node ready', value=round(full['ready_s'], 1), unit='s', target='< 30 s',
        met=full['ready_s'] < 30)
    if full['stop_s'] is not None:
        row(figure='stop: every process ended (nodes, then the recorder)', value=full['stop_s'], unit='s',
            target='< 10 s', met=full['stop_s'] < 10)
    if full['report_s'] is not None:
        row(figure=f'report from the bag ({SIM_SECONDS:g} s of sim time, 4 plots)', value=round(full['report_s'], 1),
            unit='s', target='< 30 s', met=full['report_s'] < 30)


if __name__ == '__main__':
    main()
