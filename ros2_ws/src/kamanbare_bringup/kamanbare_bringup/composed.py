"""Composed mode: the graph's nodes as components of one process, sharing one executor.

``scripts/run --composed`` (or ``ros2 run kamanbare_bringup composed --scenario walk``) runs the
nodes of ``config/graph.yaml`` (all but the recorder) in this one process, as ROS 2 composition
does with C++ components: the same node classes, names, namespace, parameters and topics as the
separate processes, so ``ros2 topic echo`` from outside sees the same graph. One executor thread
runs every callback, driven by the sim's loop (a callback, then the sim's next tick when it is
due); the communication node's TCP server runs its asyncio loop in the main thread, which also
takes SIGINT/SIGTERM.

Executors (``--executor``): ``events`` (rclpy.experimental's EventsExecutor, the default: the
fastest measured, and it ran the whole graph and its tests without hanging) or ``single`` (rclpy's
SingleThreadedExecutor); why not the MultiThreadedExecutor: ``kamanbare_common.node.make_executor``.
Parameters:
each node gets the ``ros__parameters`` of its parameter files (sections ``/**``, ``<name>`` or
``<namespace>/<name>``) and the graph's parameters, written to one parameter file keyed by each
node's full name.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import tempfile
import threading

from kamanbare_common.node import EXECUTORS

from . import graph as gr

# (package, executable) -> (module, class) of the node the executable runs
NODE_CLASSES = {
    ('kamanbare_sim', 'sim'): ('kamanbare_sim.sim_node', 'SimNode'),
    ('kamanbare_actuators', 'actuators_control'): ('kamanbare_actuators.actuators_node', 'ActuatorsControl'),
    ('kamanbare_general_control', 'general_control'):
        ('kamanbare_general_control.general_control_node', 'GeneralControl'),
    ('kamanbare_mission', 'mission_control'): ('kamanbare_mission.mission_control_node', 'MissionControl'),
    ('kamanbare_mission', 'environmental_inspection'):
        ('kamanbare_mission.inspection_node', 'EnvironmentalInspection'),
    ('kamanbare_mission', 'communication'): ('kamanbare_mission.communication_node', 'Communication'),
    ('kamanbare_description', 'state_publisher'): ('kamanbare_description.state_publisher', 'StatePublisher'),
}
DEFAULT_EXECUTOR = 'events'     # measured: see the README's benchmarks (bench_closed_loop)
READY_LINE = 'nodes in one process'


def node_parameters(spec: gr.NodeSpec) -> dict:
    """The parameters a node of the plan gets: its files' sections for it, then the graph's values."""
    import yaml
    params: dict = {}
    keys = ('/**', '**', spec.name, f'{spec.namespace.rstrip("/")}/{spec.name}', f'/{spec.name}')
    for f in spec.params_files:
        with open(f) as fh:
            data = yaml.safe_load(fh) or {}
        for k in keys:
            section = data.get(k) or {}
            params.update(section.get('ros__parameters') or {})
    params.update(spec.all_parameters())
    return params


def parameter_file(plan_nodes, path) -> str:
    """One parameter file with a section per node, keyed by its full name."""
    import yaml
    doc = {f'{n.namespace.rstrip("/")}/{n.name}': {'ros__parameters': node_parameters(n)} for n in plan_nodes}
    with open(path, 'w') as fh:
        yaml.safe_dump(doc, fh, sort_keys=True)
    return str(path)


def component_nodes(plan: gr.Plan) -> list:
    """The plan's nodes that run as components (every node but the recorder); a clear error for others."""
    nodes = [n for n in plan.nodes if n.role != 'recorder']
    for n in nodes:
        if (n.package, n.executable) not in NODE_CLASSES:
            raise gr.GraphError(f'node {n.name}: {n.package}/{n.executable} has no component class for the '
                                f'composed mode (known: {sorted(e for _, e in NODE_CLASSES)})')
    return nodes


def composed_command(plan: gr.Plan, overrides: dict, graph_path, run_dir, executor: str = DEFAULT_EXECUTOR) -> list:
    """The command line of one process that runs the plan's nodes composed (``scripts/run --composed``
    starts it as a child; it prints ``READY_LINE`` once every node exists).

    With a recorder in the plan the nodes wait 3 s after they are created (``--hold``), so the
    recorder subscribes to their topics before the first tick."""
    component_nodes(plan)      # a node without a component class is an error before anything starts
    hold = 3.0 if any(n.role == 'recorder' for n in plan.nodes) else 0.0
    cmd = [str(gr.executable_path('kamanbare_bringup', 'composed')), '--scenario', plan.scenario,
           '--namespace', plan.namespace, '--run-dir', str(run_dir), '--executor', executor, '--hold', f'{hold:g}']
    if graph_path:
        cmd += ['--graph', str(graph_path)]
    for k, v in overrides.items():
        cmd += ['--set', f'{k}={gr.format_param(v)}']
    return cmd


def make_executor(kind: str, context=None):
    from kamanbare_common.node import make_executor as make
    return make(kind, context)


def spin_with_sim(executor, sim, stop: threading.Event, log=print, failed=None):
    """One thread for every callback: a callback (or the wait for one), then the sim's tick when due.

    Ending on its own (an error), it stops the process: SIGTERM to itself ends the main thread's wait.
    """
    import rclpy
    try:
        while not stop.is_set() and rclpy.ok():
            if sim is None:
                executor.spin_once(timeout_sec=0.1)
                continue
            if sim.needs_spin():
                executor.spin_once(timeout_sec=sim.wait_time())
            if stop.is_set() or not rclpy.ok():
                break
            sim.poll()
    except Exception as exc:  # noqa: BLE001 - a shutdown racing with a callback is the end; else report
        if rclpy.ok() and not stop.is_set():
            log(f'[composed] executor stopped: {type(exc).__name__}: {exc}')
            if failed is not None:
                failed.append(exc)
    finally:
        if not stop.is_set():
            stop.set()
            os.kill(os.getpid(), signal.SIGTERM)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='composed', description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', help="scenario of the graph file (its nodes' parameters; default: the file's)")
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE', help='as scripts/run --set')
    ap.add_argument('--graph', help='graph file (default: the installed config/graph.yaml)')
    ap.add_argument('--namespace', help="robot namespace (default: the graph file's)")
    ap.add_argument('--run-dir', default='.', help='the {run} placeholder (port file, ...)')
    ap.add_argument('--executor', choices=EXECUTORS, default=DEFAULT_EXECUTOR)
    ap.add_argument('--only', help='comma-separated node names to run (default: every node but the recorder)')
    ap.add_argument('--param', action='append', default=[], metavar='NODE.NAME=VALUE',
                    help="a node's parameter over the graph file's (e.g. general_control.output_rate=0.0)")
    ap.add_argument('--hold', type=float, default=0.0, metavar='S',
                    help='wall seconds between creating the nodes and the first callback (lets a recorder '
                         'subscribe before the first tick)')
    args = ap.parse_args(argv)
    try:
        overrides = {}
        for item in args.set:
            if '=' not in item:
                raise gr.GraphError(f'--set {item}: expected NAME=VALUE')
            k, v = item.split('=', 1)
            overrides[k.strip()] = gr.parse_value(v)
        plan = gr.resolve(gr.load_graph(args.graph), args.scenario, overrides, run_dir=args.run_dir,
                          namespace=args.namespace)
        nodes = component_nodes(plan)
        if args.only:
            wanted = [w.strip() for w in args.only.split(',') if w.strip()]
            unknown = sorted(set(wanted) - {n.name for n in nodes})
            if unknown:
                raise gr.GraphError(f'--only: no such node {unknown}; have {[n.name for n in nodes]}')
            nodes = [n for n in nodes if n.name in wanted]
        by_spec = {n.name: n for n in nodes}
        for item in args.param:
            target, sep, value = item.partition('=')
            node_name, dot, pname = target.partition('.')
            if not (sep and dot and pname) or node_name not in by_spec:
                raise gr.GraphError(f'--param {item}: expected NODE.NAME=VALUE with NODE one of {sorted(by_spec)}')
            if pname == 'use_sim_time':
                by_spec[node_name].use_sim_time = bool(gr.parse_value(value))
            else:
                by_spec[node_name].parameters[pname] = gr.parse_value(value)
    except gr.GraphError as e:
        print(f'[composed] error: {e}', file=sys.stderr)
        return 2

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    tmp = tempfile.TemporaryDirectory(prefix='kamanbare-composed-')
    params = parameter_file(nodes, os.path.join(tmp.name, 'parameters.yaml'))
    rclpy.init(args=['composed', '--ros-args', '-r', f'__ns:={plan.namespace}', '--params-file', params],
               signal_handler_options=SignalHandlerOptions.NO)
    created = []
    code = 0
    stop = threading.Event()
    thread = None
    try:
        for n in nodes:
            module, cls = NODE_CLASSES[(n.package, n.executable)]
            try:
                created.append((n.name, getattr(importlib.import_module(module), cls)()))
            except (FileNotFoundError, ValueError, RuntimeError, OSError, SystemExit) as exc:
                print(f'[composed] {n.name} cannot start: {exc}', file=sys.stderr, flush=True)
                return 2
        executor = make_executor(args.executor)
        for _, node in created:
            executor.add_node(node)
        by_name = dict(created)
        sim = by_name.get('sim')
        comm = by_name.get('communication')
        failed: list = []
        thread = threading.Thread(target=spin_with_sim, args=(executor, sim, stop, print, failed), name='executor',
                                  daemon=True)
        print(f'[composed] {len(created)} {READY_LINE} ({", ".join(by_name)}), {args.executor} executor',
              flush=True)
        if args.hold > 0:
            stop.wait(args.hold)
        thread.start()
        if comm is not None:
            import asyncio
            sys.setswitchinterval(0.0005)     # the server thread must not wait behind the busy executor
            try:
                asyncio.run(comm.serve())     # returns on SIGINT/SIGTERM
            except KeyboardInterrupt:
                pass
            except (OSError, ValueError) as e:
                print(f'[composed] communication cannot serve: {e}', file=sys.stderr, flush=True)
                code = 2
        else:
            for s in (signal.SIGINT, signal.SIGTERM):
                signal.signal(s, lambda *_: stop.set())
            while not stop.wait(0.2):
                pass
    finally:
        stop.set()
        if thread is not None:
            thread.join(timeout=10.0)
        for _, node in reversed(created):
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - the rest must still be destroyed
                pass
        rclpy.try_shutdown()
        tmp.cleanup()
    if thread is not None and failed:
        return 1
    return code


if __name__ == '__main__':
    sys.exit(main())
