"""The runner: the whole robot graph, one process per node, a mission, a bag, a report.

``scripts/run`` (or ``kamanbare-run``) reads ``config/graph.yaml`` (:mod:`kamanbare_bringup.graph`),
starts every node as its own process with ``--ros-args -r __ns:=<ns>`` (and ``use_sim_time`` where
the graph says so), prefixes their output lines with their names, waits until each is ready,
drives the scenario's mission through Mission Control, shows live progress, and on the end of the
mission, ``--duration``, Ctrl-C or SIGTERM stops the nodes and then the recorder (the bag is closed
properly) and writes the run folder: ``bag/``, ``summary.json``, the plots, ``logs/<node>.log``.
A second Ctrl-C skips the report. A crashed node is reported and restarted where its restart
policy says so.

``--offline`` runs the same scenario in process instead (:func:`run_offline`,
:func:`kamanbare_evaluation.offline.run_plan`): no ROS graph, the same mission driver and summary keys.
``--set NAME=VALUE`` values are checked against their declaration in the graph file (type, range,
use by the scenario) in both modes; ``--list`` shows them.

ROS_DOMAIN_ID: the one in the environment if set; otherwise a free one is reserved for the run
(domain_coordinator; printed, so another shell can join with ``export ROS_DOMAIN_ID=<n>``).
ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST (the graph stays on this machine).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import pathlib
import signal
import sys
import time

from kamanbare_bringup import graph as gr

from .runner_mission import MissionDriver
from .runner_procs import Child, Supervisor

CLAW_LETTER = {0.0: 'o', 1.0: 'G', 2.0: 'S'}     # sim claw state: free, gripping, slipped


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog='scripts/run', description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', help='scenario of the graph file (default: its default_scenario); --list shows them')
    ap.add_argument('--list', action='store_true', help='list the scenarios and exit')
    ap.add_argument('--duration', type=float, help='sim seconds before the run ends (0: until Ctrl-C or the end '
                                                   'of the mission; default: the scenario\'s)')
    ap.add_argument('--gui', action='store_true', help='PyBullet window (implies --real-time)')
    ap.add_argument('--real-time', action='store_true', help='pace the sim to the wall clock (default: as fast as '
                                                             'the machine can, in lockstep)')
    ap.add_argument('--out', type=pathlib.Path, help='run folder (default runs/<date-time>)')
    ap.add_argument('--namespace', help='robot namespace (default: the graph file\'s, /kamanbare)')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='override a graph argument (world, comm_port, ...) or a scenario value (height, ...)')
    ap.add_argument('--no-record', action='store_true', help='no bag (and so no report)')
    ap.add_argument('--record-exclude', metavar='REGEX',
                    help='topics the recorder leaves out (e.g. "hardware/|imu|motor_commands|/clock" '
                         'for a lighter bag that still makes every plot)')
    ap.add_argument('--graph', type=pathlib.Path, help='graph file (default: the installed config/graph.yaml)')
    ap.add_argument('--ready-timeout', type=float, default=90.0, help='wall seconds for every node to be ready')
    ap.add_argument('--report-only', metavar='BAG', help='only write summary.json and the plots of an existing bag '
                                                         '(into --out, default the bag\'s parent folder)')
    ap.add_argument('--after-mission', type=float, default=1.0, metavar='S',
                    help='sim seconds to keep running (and recording) after the mission ends (default 1)')
    ap.add_argument('--offline', action='store_true',
                    help='run the scenario in process (sim, motor boards, General Control, Mission Control logic), '
                         'no ROS graph: deterministic for a seed, the same summary.json')
    ap.add_argument('--quiet', action='store_true', help='do not echo the nodes\' output (it stays in logs/)')
    ap.add_argument('--web', action='store_true', help='start the browser base station (prints its address)')
    ap.add_argument('--foxglove', action='store_true', help='start the Foxglove bridge (ws://127.0.0.1:8765)')
    ap.add_argument('--composed', action='store_true', help='every node but the recorder in one process with one '
                                                            'executor (kamanbare_bringup.composed)')
    return ap.parse_args(argv)


def choose_domain(env: dict):
    """(domain id, context manager to release it or None, how it was chosen)."""
    if env.get('ROS_DOMAIN_ID', '').strip():
        return int(env['ROS_DOMAIN_ID']), None, 'from the environment'
    try:
        import domain_coordinator
        cm = domain_coordinator.domain_id()
        return int(cm.__enter__()), cm, 'reserved with domain_coordinator'
    except Exception:  # noqa: BLE001 - no coordinator: a PID-derived id is unique enough on one machine
        return 1 + os.getpid() % 100, None, 'derived from the runner PID'


def child_environment(base: dict, domain: int) -> dict:
    env = dict(base)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)   # each child venv process must bootstrap itself
    env['ROS_DOMAIN_ID'] = str(domain)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    return env


class Monitor:
    """The runner's own rclpy node: readiness, the mission client (actions, services), progress."""

    def __init__(self, plan: gr.Plan):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

        from kamanbare_bag.record import import_type
        from kamanbare_interfaces.msg import ClawStates, MissionStatus
        from kamanbare_mission.status_msg import to_dict
        self.rclpy = rclpy
        self._status_dict = to_dict
        self.node = rclpy.create_node('kamanbare_runner', namespace=plan.namespace)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.ready: dict = {}                 # node name -> wall time it became ready
        self.sim_time = None
        self.odom_z = self.odom_z0 = None
        self.odom_xy0 = self.odom_xy = None
        self.claws: dict = {}
        self.battery_v = None
        self.status = None
        self.new_statuses: list = []
        self.warnings: dict = {}              # (name, message) -> count, for live fault lines
        self.new_faults: list = []
        self._topic_ready = {}
        self._ready_subs = {}       # topic -> readiness subscription, destroyed once its nodes are ready
        self._diag_ready = {}
        for spec in plan.nodes:
            r = spec.ready
            if 'topic' in r:
                self._topic_ready.setdefault(r['topic'], []).append(spec.name)
            elif 'diagnostic' in r:
                self._diag_ready[spec.name] = r['diagnostic']
        for topic, names in self._topic_ready.items():
            if topic in ('mission/status', 'ground_truth/odom', '/diagnostics'):
                continue    # handled by the subscriptions below
            msg_type = import_type(next(s.ready['type'] for s in plan.nodes if s.ready.get('topic') == topic))
            self._ready_subs[topic] = self.node.create_subscription(
                msg_type, topic, lambda _m, n=names: self._mark(n), qos_profile_sensor_data)
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import BatteryState
        latched = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(MissionStatus, 'mission/status', self._on_status, latched)
        # the 200 Hz odometry (and the claws) are only sampled: a second node that no executor spins
        # holds keep-last-1 subscriptions that poll() takes from, so no callback runs per message
        self.probe = rclpy.create_node('kamanbare_runner_probe', namespace=plan.namespace)
        last1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._odom_sub = self.probe.create_subscription(Odometry, 'ground_truth/odom', lambda m: None, last1)
        self._claws_sub = self.probe.create_subscription(ClawStates, 'ground_truth/claws', lambda m: None, last1)
        self.node.create_subscription(BatteryState, 'battery', self._on_battery, qos_profile_sensor_data)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        from .mission_client import RosMissionClient
        self.client = RosMissionClient(self.node)      # Mission Control's actions and services
        self._sampled = 0.0

    def _mark(self, names):
        for n in names:
            self.ready.setdefault(n, time.monotonic())

    def _on_status(self, msg):
        s = self._status_dict(msg)
        self.status = s
        self.new_statuses.append(s)
        self._mark(self._topic_ready.get('mission/status', []))

    def _on_odom(self, msg):
        st = msg.header.stamp
        self.sim_time = st.sec + st.nanosec * 1e-9
        p = msg.pose.pose.position
        if self.odom_z0 is None:
            self.odom_z0, self.odom_xy0 = p.z, (p.x, p.y)
        self.odom_z, self.odom_xy = p.z, (p.x, p.y)
        self._mark(self._topic_ready.get('ground_truth/odom', []))

    def _on_claws(self, msg):
        self.claws = {c.name: float(c.grip) for c in msg.claws}

    def _on_battery(self, msg):
        self.battery_v = float(msg.voltage)

    def _on_diag(self, msg):
        for s in msg.status:
            for node, prefix in self._diag_ready.items():
                if s.name.lstrip('/').split('/')[-1].startswith(prefix) or prefix in s.name:
                    self._mark([node])
            level = s.level[0] if isinstance(s.level, bytes) else int(s.level)
            if level >= 1:
                key = (s.name, s.message)
                self.warnings[key] = self.warnings.get(key, 0) + 1
                if self.warnings[key] == 1:
                    self.new_faults.append(('WARN', 'ERROR', 'STALE')[min(level, 3) - 1] + f' {s.name}: {s.message}')

    @staticmethod
    def _take(sub):
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, False)
        return None if got is None else got[0]

    def sample(self):
        m = self._take(self._odom_sub)
        if m is not None:
            self._on_odom(m)
        m = self._take(self._claws_sub)
        if m is not None:
            self._on_claws(m)

    def spin_once(self, timeout=0.05):
        self.executor.spin_once(timeout_sec=timeout)
        for topic in [t for t in self._ready_subs if all(n in self.ready for n in self._topic_ready[t])]:
            self.node.destroy_subscription(self._ready_subs.pop(topic))   # 200 Hz topics cost CPU
        now = time.monotonic()
        if now - self._sampled >= 0.1:
            self._sampled = now
            self.sample()

    def commander_ready(self) -> bool:
        return self.client.ready()

    def progress(self, driver: MissionDriver | None, t_start) -> str:
        s = self.status or {}
        t = '   -  ' if self.sim_time is None or t_start is None else f'{self.sim_time - t_start:6.1f}'
        legs = s.get('legs') or {}
        claws = []
        for k in range(1, 5):
            sim = CLAW_LETTER.get(self.claws.get(f'claw{k}'))
            grip = (legs.get(f'LEG{k}') or {}).get('gripping')
            claws.append(sim if sim in ('G', 'S') else ('C' if grip else 'O' if grip is False else '?'))
        batt = s.get('battery') or {}
        volts = self.battery_v if self.battery_v is not None else batt.get('voltage')
        height = s.get('height_m')
        truth = '' if self.odom_z is None else f', true {self.odom_z - self.odom_z0:+.3f} m'
        dist = ''
        if self.odom_xy is not None:
            dx, dy = self.odom_xy[0] - self.odom_xy0[0], self.odom_xy[1] - self.odom_xy0[1]
            dist = f' | moved {(dx * dx + dy * dy) ** 0.5:.2f} m'
        return (f'[run] t {t} s | {driver.describe() if driver else "no mission"} | state {s.get("state", "?")} | '
                f'height {height if height is None else f"{height:.3f}"} m{truth}{dist} | battery '
                f'{"?" if volts is None else f"{volts:.2f}"} V | claws {"".join(claws)}')

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()


def build_plan(args):
    overrides = {}
    for item in args.set:
        if '=' not in item:
            raise gr.GraphError(f'--set {item}: expected NAME=VALUE')
        k, v = item.split('=', 1)
        overrides[k.strip()] = gr.parse_value(v)
    if args.gui:
        if not (os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')):
            raise gr.GraphError('--gui needs a display (DISPLAY is not set); run without --gui for the headless sim')
        overrides.setdefault('gui', True)
        args.real_time = True
    if args.real_time:
        overrides.setdefault('real_time_factor', 1.0)
    if args.no_record:
        overrides['record'] = False
    if args.web:
        overrides['web'] = True
    if args.foxglove:
        overrides['foxglove'] = True
    graph = gr.load_graph(args.graph)
    return graph, overrides


def run(args) -> int:
    if args.report_only:
        from kamanbare_bag.bagformat import BagError

        from .report import make_report
        out = args.out or pathlib.Path(args.report_only).resolve().parent
        try:
            make_report(args.report_only, out, namespace=args.namespace)
        except BagError as e:
            print(f'[run] error: {e}', file=sys.stderr)
            return 2
        print(f'[run] wrote {out}/summary.json and the plots')
        return 0
    graph, overrides = build_plan(args)
    if args.offline and not args.list:
        return run_offline(args, graph, overrides)
    if args.list:
        print(list_text(graph, args.scenario, overrides))
        return 0
    out = (args.out or pathlib.Path('runs') / datetime.datetime.now().strftime('%Y%m%d-%H%M%S')).resolve()
    if (out / 'bag').exists():
        print(f'[run] error: {out}/bag exists already; choose another --out', file=sys.stderr)
        return 2
    plan = gr.resolve(graph, args.scenario, overrides, run_dir=out, namespace=args.namespace)
    check_sim_parameters(plan)
    out.mkdir(parents=True, exist_ok=True)
    duration = plan.duration if args.duration is None else args.duration
    children = []
    for spec in plan.nodes:
        if spec.role == 'recorder' and args.record_exclude:
            spec.arguments += ['--exclude', args.record_exclude]
        exe = gr.executable_path(spec.package, spec.executable)
        children.append(Child(spec.name, spec.command(exe), role=spec.role, policy=spec.restart,
                              required=spec.required, ready_log=spec.ready.get('log')))
    if args.composed:
        import dataclasses

        from kamanbare_bringup.composed import READY_LINE, composed_command
        # the viewers stay processes of their own (each serves from its own event loop)
        viewers = {'web_station': 'web', 'foxglove_bridge': 'foxglove'}
        inner = dataclasses.replace(plan, nodes=[n for n in plan.nodes if n.name not in viewers])
        inner_overrides = {k: v for k, v in overrides.items() if k not in viewers.values()}
        cmd = composed_command(inner, inner_overrides, args.graph, out)
        children = [c for c in children if c.role == 'recorder' or c.name in viewers] + [
            Child('composed', cmd, policy=gr.RestartPolicy('never'), required=True, ready_log=READY_LINE)]
    (out / 'commands.txt').write_text(''.join(' '.join(c.cmd) + '\n' for c in children))

    domain, domain_cm, how = choose_domain(os.environ)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env = child_environment(os.environ, domain)

    stop = {'count': 0, 'why': None}

    def on_signal(signum, _frame):
        stop['count'] += 1
        stop['why'] = stop['why'] or signal.Signals(signum).name
        if stop['count'] > 2:
            raise KeyboardInterrupt

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    sup = Supervisor(children, env, out / 'logs', echo=not args.quiet)
    say = sup.write_line
    say(f'[run] scenario {plan.scenario}: {plan.description}')
    say(f'[run] run folder {out}; namespace {plan.namespace}; ROS_DOMAIN_ID={domain} ({how}); '
        f'discovery {env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; world {plan.arguments.get("world")}, '
        f'real_time_factor {plan.arguments.get("real_time_factor")}, duration '
        f'{"until the mission ends or Ctrl-C" if not duration else f"{duration:g} s of sim time"}')
    mon = Monitor(plan)
    driver = None
    t_wall0 = time.monotonic()
    outcome = {'ready': False, 'ended_by': None}
    t_mission = wall_mission = wall_end = None
    try:
        sup.start_all()
        # ---- readiness -------------------------------------------------------------------
        deadline = time.monotonic() + args.ready_timeout
        reported = set()
        while not stop['count'] and sup.failed is None:
            mon.spin_once(0.05)
            sup.poll()
            for c in children:
                if c.log_seen:
                    mon.ready.setdefault(c.name, time.monotonic())
            for name in sorted(set(mon.ready) - reported, key=lambda n: mon.ready[n]):
                reported.add(name)
                say(f'[run] ready: {name} ({mon.ready[name] - t_wall0:.1f} s)')
            missing = [c.name for c in children if c.name not in mon.ready]
            if not missing and (not plan.mission or mon.commander_ready()):
                outcome['ready'] = True
                break
            if time.monotonic() > deadline:
                say(f'[run] error: not ready after {args.ready_timeout:g} s: '
                    + (', '.join(missing) or "Mission Control's actions and services (mission/climb_to, ...)"))
                break
        if outcome['ready']:
            missing = undeclared_parameters(mon, plan)
            if missing:
                say(f'[run] error: {missing}')
                outcome['ready'], outcome['ended_by'], outcome['code'] = False, missing, 2
        if outcome['ready']:
            say(f'[run] every node is ready ({time.monotonic() - t_wall0:.1f} s); mission of {len(plan.mission)} '
                'step(s) starts')
            port_file = out / 'communication.port'
            if port_file.is_file():
                say(f'[run] base station: scripts/base_station --port {port_file.read_text().strip()} watch   '
                    f'(other shells: export ROS_DOMAIN_ID={domain} to see the topics)')
            for line in viewer_lines(out):
                say(line)
            driver = MissionDriver(plan.mission, mon.client, log=lambda m: say(f'[run] mission {m}'))
            t_mission = mon.sim_time
            wall_mission = time.monotonic()
            last_print, last_sim, last_sim_wall = 0.0, mon.sim_time, time.monotonic()
            done_at = None
            tty = sys.stdout.isatty()
            while not stop['count'] and sup.failed is None:
                mon.spin_once(0.05)
                sup.poll()
                now = mon.sim_time if mon.sim_time is not None else 0.0
                if t_mission is None:
                    t_mission = mon.sim_time           # the first sampled odometry after ready
                statuses, mon.new_statuses = mon.new_statuses, []
                mon.client.poll()                      # goals of a Mission Control that went away
                driver.update(now, statuses)
                for f in mon.new_faults:
                    say(f'[run] diagnostics: {f}')
                mon.new_faults.clear()
                wall = time.monotonic()
                if mon.sim_time != last_sim:
                    last_sim, last_sim_wall = mon.sim_time, wall
                elif wall - last_sim_wall > 10.0:
                    say('[run] warning: sim time has not advanced for 10 s of wall time')
                    last_sim_wall = wall
                if wall - last_print >= (1.0 if tty else 2.0):
                    last_print = wall
                    say(mon.progress(driver, t_mission))
                if duration and t_mission is not None and now - t_mission >= duration:
                    outcome['ended_by'] = f'duration {duration:g} s of sim time'
                    break
                if plan.mission and driver.done:
                    if done_at is None:
                        done_at = now
                    elif now - done_at >= args.after_mission:     # the ending, in the bag too
                        outcome['ended_by'] = 'mission ' + ('failed' if driver.failed else 'done')
                        break
        if stop['count']:
            outcome['ended_by'] = f'{stop["why"]} received'
        elif sup.failed:
            outcome['ended_by'] = sup.failed
        wall_end = time.monotonic()
        say(f'[run] stopping ({outcome["ended_by"]})')
        if driver is not None:
            say(mon.progress(driver, t_mission))
    finally:
        sim_end = mon.sim_time
        mon.close()
        stopped = sup.stop()
        rclpy.try_shutdown()
        for s, h in old.items():
            signal.signal(s, h)
        if domain_cm is not None:
            domain_cm.__exit__(None, None, None)
    cpu = dict(sup.cpu_report(), runner=round(time.process_time(), 2))
    say('[run] CPU seconds per process: ' + ', '.join(f'{k} {v:.1f}' for k, v in cpu.items()))
    summary_extra = summary_facts(
        plan, ros_domain_id=domain, ended_by=outcome['ended_by'], all_ready=outcome['ready'],
        ready_after_s={n: round(t - t_wall0, 2) for n, t in mon.ready.items()},
        wall_time_s=time.monotonic() - t_wall0,
        mission_sim_time_s=None if t_mission is None or sim_end is None else sim_end - t_mission,
        mission_wall_time_s=None if wall_mission is None or wall_end is None else wall_end - wall_mission,
        driver=driver, processes={'events': sup.events, 'stopped': stopped, 'cpu_s': cpu,
                                  'restarts': {c.name: c.restarts for c in children if c.restarts}})
    code = 0 if outcome['ready'] and sup.failed is None and summary_extra['mission_ok'] is not False else 1
    code = outcome.get('code', code)
    if stop['count'] > 1:
        say('[run] second signal: no report')
        return 130
    bag = out / 'bag'
    if bag.exists():
        from .report import make_report
        try:
            summary = make_report(bag, out, extra=summary_extra, namespace=plan.namespace, log=say)
            if summary.get('mission_ok') is False and code == 0:
                say('[run] mission failed by the ground truth: ' + '; '.join(summary['mission_failed_because']))
                code = 1
            say(f'[run] wrote {out}: bag/, summary.json, ' + ', '.join(sorted(p.name for p in out.glob('*.png')))
                + ', logs/')
        except Exception as e:  # noqa: BLE001 - the run's own facts are still saved below
            say(f'[run] error: the report failed: {type(e).__name__}: {e}')
            (out / 'summary.json').write_text(json.dumps(summary_extra, indent=1, default=str))
            code = 1
    else:
        (out / 'summary.json').write_text(json.dumps(summary_extra, indent=1, default=str))
        say(f'[run] no bag recorded; wrote {out}/summary.json')
    return code


def viewer_lines(out: pathlib.Path) -> list:
    """The addresses of the browser base station and the Foxglove bridge, when they run."""
    lines = []
    web, comm, fox = out / 'web_station.port', out / 'communication.port', out / 'foxglove.port'
    if web.is_file():
        where = ''
        if comm.is_file() and not os.environ.get('KAMANBARE_TOKEN'):
            from kamanbare_mission.auth_token import default_token_path
            where = f' in {default_token_path(int(comm.read_text().strip()))}'
        lines.append(f'[run] web base station: http://127.0.0.1:{web.read_text().strip()}/   (token: the '
                     f'Communication link\'s{where})')
    if fox.is_file():
        lines.append(f'[run] Foxglove: open a connection to ws://127.0.0.1:{fox.read_text().strip()}')
    return lines


def check_sim_parameters(plan: gr.Plan):
    """Every sim parameter of the plan is one this sim has (the same check as --offline's): ROS would
    silently ignore a parameter the node does not declare."""
    from .offline import OfflineError, sim_target
    if any(n.name == 'sim' for n in plan.nodes):
        for name in plan.node('sim').parameters:
            try:
                sim_target(name)
            except OfflineError as e:
                raise gr.GraphError(str(e)) from None


def undeclared_parameters(mon, plan: gr.Plan, timeout: float = 10.0) -> str:
    """Ask each running node (its list_parameters service) whether it declares every parameter the
    graph passes it: ROS ignores the others silently. '' when all are there (or a node cannot be
    asked in time: then nothing is claimed)."""
    from rcl_interfaces.srv import ListParameters
    missing = []
    for spec in plan.nodes:
        wanted = set(spec.parameters) - {'use_sim_time'}
        if spec.role != 'node' or not wanted:
            continue
        client = mon.node.create_client(ListParameters, f'{spec.namespace.rstrip("/")}/{spec.name}/list_parameters')
        try:
            deadline = time.monotonic() + timeout
            while not client.service_is_ready() and time.monotonic() < deadline:
                mon.spin_once(0.05)
            if not client.service_is_ready():
                continue
            future = client.call_async(ListParameters.Request())
            while not future.done() and time.monotonic() < deadline:
                mon.spin_once(0.05)
            if not future.done() or future.result() is None:
                continue
            have = set(future.result().result.names)
            absent = sorted(wanted - have)
            if absent:
                missing.append(f'{spec.name} does not declare {", ".join(absent)}')
        finally:
            mon.node.destroy_client(client)
    return ('parameters the nodes would ignore: ' + '; '.join(missing)) if missing else ''


def list_text(graph: dict, scenario: str | None = None, overrides: dict | None = None) -> str:
    """``--list``: the scenarios, and every --set name with its default and meaning; with
    ``--scenario``, the values that scenario uses as it would run them (``--set`` applied)."""
    lines = []
    if scenario:
        plan = gr.resolve(graph, scenario, {k: v for k, v in (overrides or {}).items()}, resolve_files=False)
        lines.append(f'{plan.scenario}: {plan.description}; {plan.duration:g} s of sim time at most '
                     '(--duration; both modes)')
        lines.append('  --set NAME=VALUE (here with this scenario\'s values):')
        for name, (spec, value) in plan.settable.items():
            shown = 'not set' if value is None else gr.format_param(value)
            lines.append(f'    {name} = {shown}: {spec.describe()}')
        return '\n'.join(lines)
    lines.append('scenarios (--scenario NAME; --list --scenario NAME shows the values it uses):')
    for name, sc in graph.get('scenarios', {}).items():
        mark = ' (default)' if name == graph.get('default_scenario') else ''
        own = {**(sc.get('arguments') or {}), **(sc.get('values') or {})}
        lines.append(f'  {name}{mark}: {sc.get("description", "")}; {sc.get("duration", 0):g} s of sim time at most'
                     + (f'; sets {", ".join(f"{k}={gr.format_param(v)}" for k, v in own.items())}' if own else ''))
    lines.append('--set NAME=VALUE (graph and --offline runs alike):')
    for name, spec in gr.value_specs(graph).items():
        users = [s for s, sc in graph.get('scenarios', {}).items() if name in (graph.get('arguments') or {})
                 or name in gr.used_values(graph, sc)]
        lines.append(f'  {name}: {spec.describe()}'
                     + ('' if len(users) == len(graph.get('scenarios', {})) else f' [{", ".join(users)}]'))
    return '\n'.join(lines)


def summary_facts(plan: gr.Plan, *, ros_domain_id, ended_by, all_ready, ready_after_s, wall_time_s,
                  mission_sim_time_s, mission_wall_time_s, driver, processes, mode='graph') -> dict:
    """What only the run knows, for summary.json (the same keys in the graph and the offline run)."""
    facts = {
        'mode': mode, 'scenario': plan.scenario, 'description': plan.description, 'namespace': plan.namespace,
        'ros_domain_id': ros_domain_id, 'arguments': plan.arguments, 'values': plan.values,
        'ended_by': ended_by, 'all_ready': all_ready, 'ready_after_s': ready_after_s,
        'wall_time_s': round(wall_time_s, 2),
        'mission_sim_time_s': None if mission_sim_time_s is None else round(mission_sim_time_s, 3),
        'mission_wall_time_s': None if mission_wall_time_s is None else round(mission_wall_time_s, 2),
        'mission_steps': driver.results if driver else [],
        # the steps' verdict; the report adds the ground truth's (metrics.mission_verdict)
        'mission_steps_ok': bool(driver and driver.done and not driver.failed) if plan.mission else None,
        'mission_ok': bool(driver and driver.done and not driver.failed) if plan.mission else None,
        'mission_failed_because': [] if not plan.mission or (driver and driver.done and not driver.failed)
        else ['a mission step failed (mission_steps)'],
        'mission_truth': {'checked': False, 'why': 'no ground truth recorded (no bag)'},
        'processes': processes, 'real_time_factor': None,
    }
    if facts['mission_sim_time_s'] and facts['mission_wall_time_s']:
        facts['real_time_factor'] = round(facts['mission_sim_time_s'] / facts['mission_wall_time_s'], 3)
    return facts


def run_offline(args, graph, overrides) -> int:
    """``--offline``: the scenario in process (kamanbare_evaluation.offline.run_plan), no ROS graph; the
    same summary.json keys and the plots the recording allows."""
    from . import offline
    from .report import write_report
    out = (args.out or pathlib.Path('runs') / datetime.datetime.now().strftime('%Y%m%d-%H%M%S-offline')).resolve()
    plan = gr.resolve(graph, args.scenario, overrides, run_dir=out, namespace=args.namespace)
    if args.gui or args.real_time:
        raise gr.GraphError('--offline runs as fast as it can, headless: drop --gui / --real-time')
    if args.duration is not None and not (args.duration >= 0 and math.isfinite(args.duration)):
        raise gr.GraphError(f'--duration {args.duration:g}: expected sim seconds >= 0')
    say = print

    def progress(m):
        if not args.quiet:
            say(m if m.startswith('[') else f'[run] {m}')
    say(f'[run] scenario {plan.scenario} offline (in process, no ROS graph): {plan.description}')
    say(f'[run] run folder {out}; world {plan.arguments.get("world")}')
    cpu0 = time.process_time()
    try:
        rec, facts = offline.run_plan(plan, args.duration, args.after_mission, log=progress)
    except offline.OfflineError as e:
        raise gr.GraphError(str(e)) from None
    driver = facts['driver']
    sim_s = facts['sim_end'] - facts['mission_start']
    summary = summary_facts(
        plan, ros_domain_id=None, ended_by=facts['ended_by'], all_ready=True, ready_after_s={},
        wall_time_s=facts['wall_time_s'], mission_sim_time_s=sim_s, mission_wall_time_s=facts['wall_time_s'],
        driver=driver, mode='offline',
        processes={'events': [], 'stopped': {}, 'cpu_s': {'offline': round(time.process_time() - cpu0, 2)},
                   'restarts': {}})
    say(f'[run] stopping ({facts["ended_by"]})')
    out.mkdir(parents=True, exist_ok=True)
    summary = write_report(rec, out, summary, bag=None, log=say)
    say(f'[run] wrote {out}: summary.json, ' + ', '.join(sorted(p.name for p in out.glob('*.png'))))
    return 0 if summary['mission_ok'] is not False else 1


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        return run(args)
    except gr.GraphError as e:
        print(f'[run] error: {e}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
