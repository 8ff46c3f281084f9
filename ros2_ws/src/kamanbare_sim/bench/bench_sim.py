"""Benchmark of the sim: step cost against bare PyBullet, and real-time factor of the sim node.

Measured side by side in one run:

1. bare PyBullet: the same URDF on the same ground, same 1 ms step and solver settings, only
   ``stepSimulation`` (PyBullet's default joint motors on) - the floor any sim built on it pays;
2. ``SimCore.step`` (motor/H-bridge/battery/switch/claw models, no ROS) driven by a walking-like
   duty pattern, per physics step; bare and SimCore runs alternate to share the machine's state;
   and on the wall with four claws gripping (their force read and judged after every physics step);
3. the ``sim`` node as its own process with all its publishing, ``real_time_factor: 0``:
   (a) lockstep, answered at every tick by a responder node in this process (what the
   actuators node does), (b) free running (``lockstep: false``); sim seconds per wall second
   from /clock.

Prints ``BENCH {json}`` rows for scripts/benchtable.py.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pybullet as pb

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT / 'ros2_ws' / 'src' / 'kamanbare_sim'))

from kamanbare_description import model, urdf_path  # noqa: E402
from kamanbare_sim.core import CHANNELS, SimCore, SimParams  # noqa: E402

URDF = urdf_path()

PHYSICS_DT, CONTROL_DT = 0.001, 0.005
GRAPH_RATES = ('clock_rate:=100.0', 'sensor_topics_rate:=20.0')   # config/graph.yaml's sim


def row(**kw):
    print('BENCH ' + json.dumps(kw), flush=True)


def bare_step_us(steps: int, iterations: int) -> float:
    c = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    pb.setTimeStep(PHYSICS_DT, physicsClientId=c)
    pb.setPhysicsEngineParameter(numSolverIterations=iterations, physicsClientId=c)
    pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
    pb.loadURDF(str(URDF), (0, 0, model.standing_height() + 0.002), flags=pb.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=c)
    for _ in range(200):
        pb.stepSimulation(physicsClientId=c)
    t = time.process_time()
    for _ in range(steps):
        pb.stepSimulation(physicsClientId=c)
    us = (time.process_time() - t) / steps * 1e6
    pb.disconnect(c)
    return us


def walk_duty(k: int) -> np.ndarray:
    """A walking-like pattern: hips and elevations swing, a quarter period apart per leg."""
    d = np.zeros(len(CHANNELS))
    for leg in range(4):
        ph = 2 * math.pi * (k * CONTROL_DT) / 1.0 + leg * math.pi / 2
        d[leg * 4 + 0] = 0.6 * math.sin(ph)
        d[leg * 4 + 1] = 0.4 * math.cos(ph)
        d[leg * 4 + 2] = 0.2 * math.sin(ph)
    return d


def grip_duty(k: int) -> np.ndarray:
    """On the wall: the claws kept closed (gripping), the legs' motors braked."""
    d = np.zeros(len(CHANNELS))
    d[3::4] = -0.3
    return d


def core_step_us(ticks: int, iterations: int, physics_dt: float = PHYSICS_DT, world: str = 'flat') -> float:
    from kamanbare_sim import worlds
    duty = walk_duty if world == 'flat' else grip_duty
    core = SimCore(URDF, SimParams(physics_dt=physics_dt, control_dt=CONTROL_DT, solver_iterations=iterations,
                                   world=worlds.WorldParams(name=world)))
    for k in range(40):
        core.step(duty(k))
    t = time.process_time()
    for k in range(ticks):
        core.step(duty(k))
    us = (time.process_time() - t) / (ticks * core.substeps) * 1e6
    core.close()
    return us


def cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as fh:
        f = fh.read().rsplit(')', 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')


def node_rtf(lockstep: bool, seconds: float, params=()) -> tuple[float, int, float]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    exe = ROOT / 'ros2_ws' / 'install' / 'kamanbare_sim' / 'lib' / 'kamanbare_sim' / 'sim'
    env = dict(os.environ)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    proc = subprocess.Popen([str(exe), '--ros-args', '-r', '__ns:=/bench', '-p', 'real_time_factor:=0.0',
                             '-p', f'lockstep:={str(lockstep).lower()}', '-p', 'lockstep_timeout:=0.5',
                             *[x for kv in params for x in ('-p', kv)]],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('bench_responder', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pub = node.create_publisher(JointState, '/bench/motor_commands', 10)
    state = {'clock': None, 'ticks': 0}
    cmd = JointState()
    cmd.name = list(CHANNELS)
    k = [0]

    def on_pots(m):
        if lockstep:
            cmd.header.stamp = m.header.stamp
            cmd.effort = walk_duty(k[0]).tolist()
            k[0] += 1
            pub.publish(cmd)

    def on_clock(m):
        state['clock'] = m.clock.sec + m.clock.nanosec * 1e-9
        state['ticks'] += 1

    from kamanbare_general_control.sensor_frame import FrameMsg
    node.create_subscription(FrameMsg, '/bench/hardware/frame', on_pots, 10)
    node.create_subscription(Clock, '/clock', on_clock, 10)
    try:
        deadline = time.monotonic() + 60
        while state['clock'] is None or state['clock'] < 1.0:     # warmed up, discovery done
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError('the sim node published no /clock within 60 s')
        t0, w0, c0 = state['clock'], time.monotonic(), cpu_seconds(proc.pid)
        while time.monotonic() - w0 < seconds:
            ex.spin_once(timeout_sec=0.05)
        rtf = (state['clock'] - t0) / (time.monotonic() - w0)
        cpu_per_sim_s = (cpu_seconds(proc.pid) - c0) / (state['clock'] - t0)
    finally:
        proc.send_signal(2)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return rtf, proc.returncode, cpu_per_sim_s


def main():
    print('load average before the run: ' + ', '.join(f'{x:.2f}' for x in os.getloadavg())
          + f' ({os.cpu_count()} cores; other jobs on the machine slow every figure)')
    iters = SimParams().solver_iterations
    bare, core = [], []
    for _ in range(3):                       # alternate, take the best of each (least disturbed)
        bare.append(bare_step_us(3000, iters))
        core.append(core_step_us(600, iters))
    b, c = min(bare), min(core)
    runs = ', '.join(f'{x:.1f}' for x in bare), ', '.join(f'{x:.1f}' for x in core)
    print(f'bare PyBullet step: {runs[0]} us; SimCore: {runs[1]} us per 1 ms physics step '
          f'(solver_iterations {iters}, best of each taken)')
    row(figure='sim step cost per 1 ms physics step (SimCore, all models)', value=round(c, 1), unit='us',
        baseline=round(b, 1), baseline_name='bare PyBullet stepSimulation, same URDF and ground',
        ratio=round(b / c, 3), target='cost <= 2x bare (ratio >= 0.5)', met=c <= 2 * b)
    bare_rtf = PHYSICS_DT / (b * 1e-6)
    core_rtf = PHYSICS_DT / (c * 1e-6)
    row(figure='SimCore real-time factor (no ROS)', value=round(core_rtf, 2), unit='x real time',
        baseline=round(bare_rtf, 2), baseline_name='bare PyBullet', ratio=round(core_rtf / bare_rtf, 3),
        target='>= 10x', met=core_rtf >= 10)
    wall = min(core_step_us(600, iters, world='wall') for _ in range(3))
    print(f'SimCore on the wall, four claws gripping: {wall:.1f} us per physics step (best of 3)')
    row(figure='sim step cost on the wall, four claws gripping (grip force measured every physics step)',
        value=round(wall, 1), unit='us', baseline=round(c, 1), baseline_name='SimCore walking on flat ground',
        ratio=round(c / wall, 3), target='cost <= 2x bare (ratio to bare >= 0.5)', met=wall <= 2 * b)
    c25 = core_step_us(600, iters, 0.0025)
    row(figure='SimCore real-time factor at physics_dt 2.5 ms (not the default; for comparison)',
        value=round(0.0025 / (c25 * 1e-6), 2), unit='x real time', baseline=round(core_rtf, 2),
        baseline_name='SimCore at 1 ms', ratio=round(0.0025 / (c25 * 1e-6) / core_rtf, 3), target='>= 10x',
        met=0.0025 / (c25 * 1e-6) >= 10)
    from domain_coordinator import domain_id
    with domain_id() as dom:
        os.environ['ROS_DOMAIN_ID'] = str(dom)
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        for lockstep in (True, False):
            rtf, rc, cpu_per_sim_s = node_rtf(lockstep, 8.0)
            what = 'lockstep, answered every tick by a responder node' if lockstep else 'free running (lockstep off)'
            print(f'sim node ({what}): {rtf:.2f}x real time, exit code {rc}')
            row(figure=f'sim node real-time factor, {what}', value=round(rtf, 2), unit='x real time',
                baseline=round(bare_rtf, 2), baseline_name='bare PyBullet (physics only)',
                ratio=round(rtf / bare_rtf, 3), target='>= 10x', met=rtf >= 10)
            if lockstep:
                # the node's own CPU per tick (physics, models, publishing, executor) over bare PyBullet's
                # CPU for the same 5 physics steps; CPU, not wall time: the responder and other work on
                # the machine do not count
                bare_cpu = b * 1e-6 / PHYSICS_DT
                cost = cpu_per_sim_s / bare_cpu
                print(f'sim node CPU: {cpu_per_sim_s:.3f} s per sim s; bare PyBullet {bare_cpu:.3f} s per sim s')
                row(figure='sim node step (lockstep, its CPU per tick) / bare PyBullet step', value=round(cost, 3),
                    unit='x bare', baseline=round(bare_cpu, 3), baseline_name='bare PyBullet CPU s per sim s',
                    ratio=round(1 / cost, 3), target='<= 1.1x bare', met=cost <= 1.1)
                # the same with the graph file's topic rates (/clock at 100 Hz instead of every tick)
                _, _, graph_cpu = node_rtf(True, 8.0, GRAPH_RATES)
                cost = graph_cpu / bare_cpu
                print(f'sim node CPU with the graph file\'s rates: {graph_cpu:.3f} s per sim s')
                row(figure="sim node step (lockstep, the graph file's topic rates) / bare PyBullet step",
                    value=round(cost, 3), unit='x bare', baseline=round(bare_cpu, 3),
                    baseline_name='bare PyBullet CPU s per sim s', ratio=round(1 / cost, 3), target='<= 1.1x bare',
                    met=cost <= 1.1)

    print('load average after the run: ' + ', '.join(f'{x:.2f}' for x in os.getloadavg()))


if __name__ == '__main__':
    main()
