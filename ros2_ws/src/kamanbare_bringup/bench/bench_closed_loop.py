"""Closed-loop speed: sim, actuators_control and general_control walking in lockstep through the
chain, as fast as they can, against the same loop in one process without ROS
(kamanbare_evaluation.offline), all measured in this run.

* three processes, with the graph file's parameters (lockstep, message rates) of the walk scenario;
* the same three nodes composed in one process (kamanbare_bringup.composed --only ...), once per
  executor: rclpy's SingleThreadedExecutor, MultiThreadedExecutor and the experimental
  EventsExecutor (a run that does not advance within the deadline is reported as hung, not as a
  figure);
* baseline: the in-process loop's real-time factor.

Figures: real-time factor (sim seconds per wall second from /clock, after the start-up), CPU cores
per process. Target: the three processes at >= 0.8 of the in-process loop.
Prints 'BENCH {json}' rows for scripts/bench.
"""

import json
import os
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT / 'ros2_ws' / 'src' / 'kamanbare_bringup'))
WALL_SECONDS = 15.0
CORE = ('sim', 'actuators_control', 'general_control')
EXECUTORS = ('single', 'events')


def cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as fh:
        f = fh.read().rsplit(')', 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')


def child_env():
    env = dict(os.environ)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


def commands(composed_executor=None):
    """{name: command} of the walk scenario's three core nodes, or one composed process."""
    from kamanbare_bringup import graph as gr
    overrides = {'record': False, 'comm_port': 0}
    plan = gr.resolve(gr.load_graph(), 'walk', overrides)
    if composed_executor:
        return {f'composed ({composed_executor})': [
            str(gr.executable_path('kamanbare_bringup', 'composed')), '--scenario', 'walk', '--only', ','.join(CORE),
            '--executor', composed_executor, '--set', 'record=false', '--set', 'comm_port=0']}
    return {n.name: n.command(gr.executable_path(n.package, n.executable)) for n in plan.nodes if n.name in CORE}


def graph_rtf(cmds, deadline_s=90.0):
    """(real-time factor, {process: CPU cores}) of the walking loop, or (None, reason)."""
    from geometry_msgs.msg import Twist
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    env = child_env()
    procs = {k: subprocess.Popen(c, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for k, c in cmds.items()}
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('bench_clock', context=ctx)
    last = {}
    node.create_subscription(Clock, '/clock', lambda m: last.update(t=m.clock.sec + m.clock.nanosec * 1e-9),
                             qos_profile_sensor_data)
    cmd = node.create_publisher(Twist, '/kamanbare/cmd_vel', 10)

    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin(sec):
        ex.spin_once(timeout_sec=sec)
    try:
        deadline = time.monotonic() + deadline_s
        while cmd.get_subscription_count() == 0 or 't' not in last:
            spin(0.05)
            if time.monotonic() > deadline:
                return None, 'did not start'
        go = Twist()
        go.linear.x = 0.1
        cmd.publish(go)
        t_go = last['t']
        while last['t'] < t_go + 2.0:           # past the start (standing up, the first strides)
            spin(0.1)
            if time.monotonic() > deadline:
                return None, f'hung: sim time stuck at {last["t"]:.3f} s'
        cpu0 = {k: cpu_seconds(p.pid) for k, p in procs.items()}
        t0, w0 = last['t'], time.monotonic()
        while time.monotonic() - w0 < WALL_SECONDS:
            spin(0.1)
        t1, w1 = last['t'], time.monotonic()
        if t1 <= t0:
            return None, 'hung: sim time stopped advancing'
        cpu = {k: (cpu_seconds(p.pid) - cpu0[k]) / (w1 - w0) for k, p in procs.items()}
        return (t1 - t0) / (w1 - w0), cpu
    finally:
        for p in procs.values():
            p.send_signal(2)
        for p in procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def row(**kw):
    print('BENCH ' + json.dumps(kw), flush=True)


def main():
    from domain_coordinator import domain_id

    from kamanbare_evaluation import offline
    print('load average before: ' + ', '.join(f'{x:.2f}' for x in os.getloadavg()) + f' ({os.cpu_count()} cores)')
    cpu0 = time.process_time()
    r = offline.run('walk', duration=10.0, speed=0.1)
    offline_cpu = (time.process_time() - cpu0) / r.duration      # CPU seconds per sim second
    offline_rtf = r.duration / r.wall_time
    results = {}
    with domain_id() as dom:
        os.environ['ROS_DOMAIN_ID'] = str(dom)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        results['processes'] = graph_rtf(commands())
        for ex in EXECUTORS:
            results[ex] = graph_rtf(commands(ex), deadline_s=60.0)
    print('load average after: ' + ', '.join(f'{x:.2f}' for x in os.getloadavg()))
    print(f'in-process loop (no ROS): {offline_rtf:.2f}x real time, {offline_cpu:.3f} CPU s per sim s')
    for what, (rtf, cpu) in results.items():
        if rtf is None:
            print(f'{what}: {cpu}')
        else:
            print(f'{what}: {rtf:.2f}x real time, {sum(cpu.values()) / rtf:.3f} CPU s per sim s; CPU (cores) '
                  + ', '.join(f'{k} {v:.2f}' for k, v in cpu.items()))
    rtf, cpu = results['processes']
    if rtf is not None:
        row(figure='closed loop, 3 processes in lockstep through the chain, real-time factor', value=round(rtf, 2),
            unit='x', baseline=round(offline_rtf, 2), baseline_name='same loop in one process, no ROS',
            ratio=round(rtf / offline_rtf, 2), target='ratio >= 0.8', met=rtf / offline_rtf >= 0.8)
        row(figure='closed loop CPU, all 3 processes', value=round(sum(cpu.values()), 2), unit='cores',
            baseline=None, baseline_name=', '.join(f'{k} {v:.2f}' for k, v in cpu.items()), ratio=None, target='',
            met=None)
        # on a loaded machine the real-time factors say how much CPU each got; CPU per sim second does not
        per = sum(cpu.values()) / rtf
        row(figure='closed loop, 3 processes: CPU seconds per sim second', value=round(per, 3), unit='CPU s',
            baseline=round(offline_cpu, 3), baseline_name='same loop in one process, no ROS',
            ratio=round(offline_cpu / per, 2), target='ratio >= 0.8', met=offline_cpu / per >= 0.8)
    for ex in EXECUTORS:
        rtf, cpu = results[ex]
        if rtf is not None:
            per = sum(cpu.values()) / rtf
            row(figure=f'closed loop, 3 nodes composed, {ex} executor: CPU seconds per sim second',
                value=round(per, 3), unit='CPU s', baseline=round(offline_cpu, 3),
                baseline_name='same loop in one process, no ROS', ratio=round(offline_cpu / per, 2), target='',
                met=None)
        row(figure=f'closed loop, 3 nodes composed in one process, {ex} executor, real-time factor',
            value=None if rtf is None else round(rtf, 2), unit='x' if rtf is not None else cpu,
            baseline=round(offline_rtf, 2), baseline_name='same loop in one process, no ROS',
            ratio=None if rtf is None else round(rtf / offline_rtf, 2), target='', met=None)


if __name__ == '__main__':
    main()
