"""ros2 launch kamanbare_bringup kamanbare.launch.py [scenario:=trunk] [world:=tree] [record:=true] [gui:=false]
[comm_port:=0] [real_time_factor:=1.0] [namespace:=/kamanbare] [out:=runs/launch-<time>] [nodes:=a,b,...]

Starts the graph of config/graph.yaml, the file scripts/run's runner reads, through the same
kamanbare_bringup.graph.resolve(): the same nodes, parameter files and parameters (the scenario's
world and per-node overrides included), and the same process rules as the runner:

* ``when``: a node whose argument is false is not started (``record:=false``: no recorder).
* ``restart``/``max_restarts``/``restart_delay``: ``on-failure`` starts a node again only after a
  non-zero exit (or a signal), at most ``max_restarts`` times, ``restart_delay`` s later; ``never``
  does not; nothing is restarted once the launch is shutting down.
* ``required``: when a required node ends and is not restarted, the launch shuts down.
* ``role: recorder``: started first, in its own session (a Ctrl-C in the terminal does not reach
  it), and sent SIGINT only once every other node has ended, so the bag holds their last messages.
* The run folder (``out``) is made by the launch; communication writes its port there
  (``comm_port:=0``, the default, is any free port; the node prints it).
* ``gui:=true`` without a display fails at once, with the reason, before anything starts.

Every graph argument and scenario value is a launch argument (empty: the scenario's, else the
graph's default), checked as the runner's ``--set`` is.
``nodes:=`` starts only the named graph nodes on this host (the graph split across machines).
The mission is driven from the base station (scripts/base_station) or with ``ros2 topic pub`` on
mission/command. Jazzy launch and launch_ros APIs only; they are imported inside
generate_launch_description(), so the graph-side functions work where launch is not installed.
"""

import datetime
import os
import shutil

FIXED_ARGUMENTS = {
    'scenario': ('', "scenario of graph.yaml whose world, node parameters and values to use (empty: the graph's "
                     'default_scenario)'),
    'namespace': ('', "robot namespace (empty: the graph's, /kamanbare)"),
    'out': ('', 'run folder for the bag and the communication port file, made by the launch '
                '(empty: runs/launch-<date-time>)'),
    'nodes': ('', 'comma-separated graph nodes to start on this host (empty: all of them)'),
    'graph': ('', 'graph file (empty: the installed config/graph.yaml)'),
}
LAUNCH_DEFAULTS = {'real_time_factor': '1.0'}     # interactive: the sim paced to the wall clock


def launch_arguments(graph) -> dict:
    """name -> (default, description) of every launch argument: the fixed ones, then every argument
    and scenario value of the graph (what the runner's --set takes), with the graph's help."""
    from kamanbare_bringup import graph as gr
    args = dict(FIXED_ARGUMENTS)
    arguments = graph.get('arguments') or {}
    for name, spec in gr.value_specs(graph).items():
        default = LAUNCH_DEFAULTS.get(name, '')
        if default:
            what = f'{spec.describe()}; {default} here'
        elif name in arguments:
            what = f"{spec.describe()}; empty: the scenario's, else the graph's"
        else:
            what = f"scenario value: {spec.describe()}; empty: the scenario's"
        args[name] = (default, what)
    return args


def plan_for(values: dict, graph_path=None):
    """Launch-free: (plan, run folder, graph) for these launch argument values (strings, as launch gives them).
    GraphError names a bad argument, scenario or node."""
    from kamanbare_bringup import graph as gr
    graph = gr.load_graph(graph_path or values.get('graph') or None)
    overrides = {}
    for name in gr.value_specs(graph):
        text = values.get(name, LAUNCH_DEFAULTS.get(name, ''))
        if text not in (None, ''):
            overrides[name] = gr.parse_value(text)
    out = values.get('out') or os.path.join('runs', 'launch-' + datetime.datetime.now().strftime('%Y%m%d-%H%M%S'))
    out = os.path.abspath(out)
    plan = gr.resolve(graph, values.get('scenario') or None, overrides, run_dir=out,
                      namespace=values.get('namespace') or None)
    wanted = [n.strip() for n in (values.get('nodes') or '').split(',') if n.strip()]
    if wanted:
        known = [n['name'] for n in graph['nodes']]
        unknown = sorted(set(wanted) - set(known))
        if unknown:
            raise gr.GraphError(f'nodes:={values["nodes"]}: no graph node {", ".join(unknown)}; '
                                f'have {", ".join(known)}')
        plan.nodes = [n for n in plan.nodes if n.name in wanted]
    return plan, out, graph


def node_entries(values: dict, graph_path=None) -> list:
    """Launch-free: the keyword arguments of one launch_ros Node per graph node started, in start order."""
    plan, _, _ = plan_for(values, graph_path)
    return [node_kwargs(spec) for spec in plan.nodes]


def node_kwargs(spec) -> dict:
    kwargs = {
        'package': spec.package, 'executable': spec.executable, 'namespace': spec.namespace,
        'arguments': list(spec.arguments),
        'parameters': [str(f) for f in spec.params_files] + [spec.all_parameters()],
        'output': 'screen',
        # the label of its output lines; the node keeps its own name, as under the runner (a __node
        # remap would make launch warn about a duplicate name on every restart)
        'exec_name': spec.name,
    }
    if spec.role == 'recorder':
        setsid = shutil.which('setsid')
        if setsid:        # its own session: a terminal's Ctrl-C reaches the nodes, not the recorder
            kwargs['prefix'] = setsid
    return kwargs


class GraphProcesses:
    """The launch actions of one plan, with the graph's restart, required and recorder rules."""

    def __init__(self, plan):
        self.plan = plan
        self.restarts = {spec.name: 0 for spec in plan.nodes}
        self.running = set()          # names of the non-recorder nodes whose process runs
        self.recorders = []           # StoppedLast actions

    def entities(self):
        return [e for spec in self.plan.nodes for e in self.start(spec)]

    def start(self, spec, context=None):
        from launch.actions import RegisterEventHandler
        from launch.event_handlers import OnProcessExit, OnProcessStart
        from launch_ros.actions import Node
        if context is not None and context.is_shutdown:
            return []
        kwargs = node_kwargs(spec)
        if spec.role == 'recorder':
            action = stopped_last_class()(graph=self, **kwargs)
            self.recorders.append(action)
        else:
            action = Node(**kwargs)
        return [
            RegisterEventHandler(OnProcessStart(target_action=action,
                                                on_start=lambda event, ctx: self.on_start(spec))),
            RegisterEventHandler(OnProcessExit(target_action=action,
                                               on_exit=lambda event, ctx: self.on_exit(spec, event, ctx))),
            action,
        ]

    def on_start(self, spec):
        if spec.role != 'recorder':
            self.running.add(spec.name)

    def on_exit(self, spec, event, context):
        from launch.actions import EmitEvent, LogInfo, OpaqueFunction, TimerAction
        from launch.events import Shutdown
        self.running.discard(spec.name)
        code = event.returncode
        out = []
        if context.is_shutdown:
            if not self.running:
                for rec in self.recorders:
                    out += rec.stop_now(context) or []
            return out
        policy = spec.restart
        if policy.should_restart(code, self.restarts[spec.name]):
            self.restarts[spec.name] += 1
            out.append(LogInfo(msg=f'[graph] {spec.name} exited with code {code}: restarting it in '
                                   f'{policy.delay:g} s ({self.restarts[spec.name]}/{policy.max_restarts})'))
            out.append(TimerAction(period=policy.delay, actions=[
                OpaqueFunction(function=lambda ctx: self.start(spec, ctx))]))
            return out
        if spec.required:
            reason = f'required node {spec.name} exited with code {code}'
            out += [LogInfo(msg=f'[graph] {reason}: shutting down'), EmitEvent(event=Shutdown(reason=reason))]
        elif policy.mode != 'never' and code != 0:
            out.append(LogInfo(msg=f'[graph] {spec.name} exited with code {code}; not restarted '
                                   f'({self.restarts[spec.name]} restarts of at most {policy.max_restarts})'))
        return out


_STOPPED_LAST = None


def stopped_last_class():
    """launch_ros Node whose shutdown (SIGINT, then the SIGTERM/SIGKILL timers) waits for the other nodes."""
    global _STOPPED_LAST
    if _STOPPED_LAST is None:
        from launch_ros.actions import Node

        class StoppedLast(Node):
            def __init__(self, *, graph, **kwargs):
                super().__init__(**kwargs)
                self._graph = graph
                self._deferred = False

            def _shutdown_process(self, context, *, send_sigint):
                if self._graph.running:
                    self._deferred = True      # GraphProcesses.on_exit stops it after the last node
                    return None
                # in its own session it never got the terminal's SIGINT: always send it
                return super()._shutdown_process(context, send_sigint=True)

            def stop_now(self, context):
                if not self._deferred:
                    return None
                self._deferred = False
                return super()._shutdown_process(context, send_sigint=True)

        _STOPPED_LAST = StoppedLast
    return _STOPPED_LAST


def _graph_actions(context, *args, **kwargs):
    from launch.actions import LogInfo

    from kamanbare_bringup import graph as gr
    values = dict(context.launch_configurations)
    plan, out, graph = plan_for(values)
    gr.check_display(plan.arguments)
    os.makedirs(out, exist_ok=True)
    actions = []
    unknown = sorted(set(values) - set(launch_arguments(graph)))
    if unknown:
        actions.append(LogInfo(msg=f'[graph] warning: not arguments of the graph, ignored: {", ".join(unknown)}'))
    names = ', '.join(n.name for n in plan.nodes)
    actions.append(LogInfo(msg=f'[graph] scenario {plan.scenario}, run folder {out}, nodes: {names}'))
    return actions + GraphProcesses(plan).entities()


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from kamanbare_bringup import graph as gr
    arguments = launch_arguments(gr.load_graph())
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=d, description=desc) for k, (d, desc) in arguments.items()]
        + [OpaqueFunction(function=_graph_actions)])
