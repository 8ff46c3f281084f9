"""ros2 launch kamanbare_bringup kamanbare.launch.py [namespace:=/kamanbare] [world:=flat] [gui:=false]
[record:=true] [scenario:=trunk] [out:=runs/launch-<time>]

Starts the graph of config/graph.yaml, the file scripts/run's runner reads, through the same
kamanbare_bringup.graph.resolve(): the same nodes, parameter files and parameters (the scenario's
world and per-node overrides included). It only starts the graph; the mission is driven from the
base station (scripts/base_station) or with `ros2 topic pub` on mission/command. Jazzy launch and
launch_ros APIs only; they are imported inside generate_launch_description(), so this file can be
imported (and its node list checked) where launch is not installed.
"""

import datetime
import os

ARGUMENTS = {
    'namespace': ('/kamanbare', 'robot namespace'),
    'world': ('', "sim world: flat | slope | wall | tree (empty: the scenario's)"),
    'gui': ('false', 'PyBullet window (the sim then runs at real time)'),
    'record': ('true', 'record every topic with kamanbare-bag into <out>/bag'),
    'scenario': ('', "scenario of graph.yaml whose world and node parameters to use (empty: the graph's default)"),
    'out': ('', 'run folder for the bag and the communication port file (default runs/launch-<date-time>)'),
}


def node_entries(values: dict, graph_path=None) -> list:
    """Launch-free: the keyword arguments of one launch_ros Node per graph node, for these launch
    argument values (strings, as launch gives them)."""
    from kamanbare_bringup import graph as gr
    graph = gr.load_graph(graph_path)
    overrides = {'record': values.get('record', 'true').lower() in ('1', 'true', 'yes', 'on')}
    gui = values.get('gui', 'false').lower() in ('1', 'true', 'yes', 'on')
    overrides['gui'] = gui
    overrides['real_time_factor'] = 1.0     # interactive default; the runner's --real-time off is for batch runs
    if values.get('world'):
        overrides['world'] = values['world']
    out = values.get('out') or os.path.join('runs', 'launch-' + datetime.datetime.now().strftime('%Y%m%d-%H%M%S'))
    plan = gr.resolve(graph, values.get('scenario') or None, overrides, run_dir=os.path.abspath(out),
                      namespace=values.get('namespace') or None)
    entries = []
    for spec in plan.nodes:
        entries.append({
            'package': spec.package, 'executable': spec.executable, 'name': spec.name if spec.role == 'node' else None,
            'namespace': spec.namespace, 'arguments': list(spec.arguments),
            'parameters': [str(f) for f in spec.params_files] + [spec.all_parameters()],
            'respawn': spec.restart.mode != 'never', 'respawn_delay': spec.restart.delay,
            'output': 'screen',
        })
    return entries


def _nodes(context, *args, **kwargs):
    from launch_ros.actions import Node
    values = {k: _config(k).perform(context) for k in ARGUMENTS}
    actions = []
    for e in node_entries(values):
        kwargs = {k: v for k, v in e.items() if v is not None}
        actions.append(Node(**kwargs))
    return actions


def _config(name):
    from launch.substitutions import LaunchConfiguration
    return LaunchConfiguration(name)


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=d, description=desc) for k, (d, desc) in ARGUMENTS.items()]
        + [OpaqueFunction(function=_nodes)])
