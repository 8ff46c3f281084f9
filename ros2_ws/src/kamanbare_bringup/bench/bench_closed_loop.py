"""Closed-loop speed: sim, actuators_control and general_control as processes, walking in lockstep
as fast as they can, against the same loop in one process without ROS (kamanbare_bringup.offline).

Figures: the graph's real-time factor (sim seconds per wall second, from /clock), its CPU use per
process, and the in-process loop's real-time factor. Target: the graph at >= 1.5x real time.
Prints 'BENCH {json}' rows for scripts/bench.
"""

import json
import os
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[4]
INSTALL = ROOT / 'ros2_ws' / 'install'
WALL_SECONDS = 20.0


def exe(pkg, name):
    return [str(INSTALL / pkg / 'lib' / pkg / name)]


def cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as fh:
        f = fh.read().rsplit(')', 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')


def graph_rtf():
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    env = dict(os.environ)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env['ROS_DOMAIN_ID'] = str(100 + os.getpid() % 100)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    args = ['--ros-args', '-r', '__ns:=/kamanbare']
    procs = {
        'sim': subprocess.Popen(exe('kamanbare_sim', 'sim') + args + ['-p', 'real_time_factor:=0.0'], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        'actuators_control': subprocess.Popen(exe('kamanbare_actuators', 'actuators_control') + args + [
            '-p', 'use_sim_time:=true'], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        'general_control': subprocess.Popen(exe('kamanbare_general_control', 'general_control') + args + [
            '-p', 'use_sim_time:=true'], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
    }
    rclpy.init()
    node = rclpy.create_node('bench_clock')
    last = {}
    node.create_subscription(Clock, '/clock', lambda m: last.update(t=m.clock.sec + m.clock.nanosec * 1e-9),
                             qos_profile_sensor_data)
    try:
        deadline = time.monotonic() + 60
        while 't' not in last or last['t'] < 3.0:  # past start-up (general_control's first references)
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() > deadline:
                raise RuntimeError('the graph did not start')
        cpu0 = {k: cpu_seconds(p.pid) for k, p in procs.items()}
        t0, w0 = last['t'], time.monotonic()
        while time.monotonic() - w0 < WALL_SECONDS:
            rclpy.spin_once(node, timeout_sec=0.1)
        t1, w1 = last['t'], time.monotonic()
        cpu = {k: (cpu_seconds(p.pid) - cpu0[k]) / (w1 - w0) for k, p in procs.items()}
        return (t1 - t0) / (w1 - w0), cpu
    finally:
        for p in procs.values():
            p.terminate()
        for p in procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        node.destroy_node()
        rclpy.try_shutdown()


def main():
    sys.path.insert(0, str(ROOT / 'ros2_ws' / 'src' / 'kamanbare_bringup'))
    from kamanbare_bringup import offline
    r = offline.run('walk', duration=10.0)
    offline_rtf = r.duration / r.wall_time
    rtf, cpu = graph_rtf()
    print('graph CPU (cores) per process: ' + ', '.join(f'{k} {v:.2f}' for k, v in cpu.items()))
    print('BENCH ' + json.dumps(dict(
        figure='closed loop (3 processes, lockstep) real-time factor', value=round(rtf, 2), unit='x',
        baseline=round(offline_rtf, 2), baseline_name='same loop in one process, no ROS',
        ratio=round(rtf / offline_rtf, 2), target='>= 1.5x real time', met=rtf >= 1.5)))
    print('BENCH ' + json.dumps(dict(
        figure='closed loop CPU, all 3 processes', value=round(sum(cpu.values()), 2), unit='cores', baseline=None,
        baseline_name='', ratio=None, target='', met=None)))


if __name__ == '__main__':
    main()
