"""The node graph description (``config/graph.yaml``), without ROS: parsing, scenarios, commands.

One file describes the graph; the runner (:mod:`kamanbare_evaluation.runner`) and the launch file
(``launch/kamanbare.launch.py``) both read it through :func:`load_graph` and :func:`resolve`, so
they start the same processes with the same parameters.

Keys of the file:

* ``namespace`` (``/kamanbare``), ``use_sim_time`` (default for every node).
* ``nodes``: a list, in start order, of ``name``, ``package``, ``executable``, ``arguments`` (list,
  before ``--ros-args``), ``params_files`` (``<package>/<path in its share directory>``),
  ``parameters`` (dict), ``use_sim_time``, ``role`` (``node`` or ``recorder``: stopped last, with
  SIGINT), ``when`` (an argument name: the node runs only when that argument is true),
  ``restart`` (``never`` | ``on-failure`` | ``always``), ``max_restarts`` (3), ``restart_delay`` (1 s),
  ``required`` (its end, when not restarted, ends the run) and ``ready`` (what shows it is up:
  ``{topic, type}`` = its first message, ``{diagnostic: prefix}`` = a /diagnostics status whose
  name starts with ``prefix``, ``{log: regex}`` = a line of its output).
* ``arguments``: named values with defaults (``world``, ``gui``, ...), overridden by a scenario's
  ``arguments`` and then by the command line (``--set name=value``) or the launch arguments.
* ``argument_help``: what each argument means (``--list`` shows it): a text, or a spec like the
  values' (``help``, ``choices``, ``min``, ``max``; the default is the argument's).
* ``values``: the scenario values (placeholders) with their specs ``{default, help, type, min, max,
  choices}``: ``type`` (bool, int, float, str) is the default's unless given (a null default needs
  it: null means "not passed", the node keeps its own default); ``--set`` values are checked
  against type, range and choices. A scenario's own ``values`` override the defaults.
* ``scenarios``: per name ``description``, ``duration`` (sim seconds, 0 = until stopped),
  ``arguments``, ``nodes`` (per-node parameter overrides), ``values`` (default overrides) and
  ``mission``: the name of a mission file (``walk`` = ``missions/walk.yaml`` in Mission Control's
  package share, ``kamanbare_mission``, found through the ament index; :func:`mission_path`), or
  inline a list of steps ``{command, args, until, inspections, timeout, always}`` or a template
  (``{template: climb_inspect_descend, target_m, inspect_every_m, speed, timeout_per_m}``). A mission
  file holds ``description``, ``uses`` (the placeholders it takes, checked) and ``mission`` (steps
  or a template, as inline).

Placeholders ``{name}`` in parameter values and arguments take the arguments, the scenario's
values, ``{run}``, ``{bag}`` and ``{ns}``; a value that is exactly one placeholder keeps the
argument's type (bool, float, ...). A node parameter that resolves to null is not passed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import os
import pathlib
import re

PACKAGE = 'kamanbare_bringup'
MISSION_PACKAGE = 'kamanbare_mission'        # missions as data: <share>/missions/<name>.yaml
MISSION_FILE_KEYS = {'description', 'uses', 'mission'}
_MISSION_NAME = re.compile(r'[A-Za-z0-9_][A-Za-z0-9_-]*')
RESTART_MODES = ('never', 'on-failure', 'always')
ROLES = ('node', 'recorder')
READY_KINDS = ('topic', 'diagnostic', 'log')
NODE_KEYS = {'name', 'package', 'executable', 'arguments', 'params_files', 'parameters', 'use_sim_time', 'role',
             'when', 'restart', 'max_restarts', 'restart_delay', 'required', 'ready'}
VALUE_KEYS = {'default', 'help', 'type', 'min', 'max', 'choices'}
VALUE_TYPES = {'bool': bool, 'int': int, 'float': float, 'str': str}
STEP_KEYS = {'command', 'args', 'until', 'inspections', 'timeout', 'always', 'target_tolerance', 'retries'}
_PLACEHOLDER = re.compile(r'\{([A-Za-z_][A-Za-z0-9_]*)\}')


class GraphError(ValueError):
    """The graph description or a scenario is invalid; the message says where."""


@dataclass(frozen=True)
class RestartPolicy:
    mode: str = 'never'
    max_restarts: int = 3
    delay: float = 1.0

    def __post_init__(self):
        if self.mode not in RESTART_MODES:
            raise GraphError(f'restart must be one of {RESTART_MODES}, got {self.mode!r}')
        if self.max_restarts < 0 or self.delay < 0:
            raise GraphError('max_restarts and restart_delay must be >= 0')

    def should_restart(self, returncode: int, restarts_so_far: int) -> bool:
        """Whether a process that ended with ``returncode`` (negative: killed by that signal) is started
        again, after ``restarts_so_far`` restarts. Never while the run is stopping (the caller's part)."""
        if self.mode == 'never' or restarts_so_far >= self.max_restarts:
            return False
        if self.mode == 'on-failure':
            return returncode != 0
        return True


@dataclass
class NodeSpec:
    name: str
    package: str
    executable: str
    namespace: str
    arguments: list = field(default_factory=list)
    params_files: list = field(default_factory=list)      # resolved file paths
    parameters: dict = field(default_factory=dict)        # without use_sim_time
    use_sim_time: bool = True
    role: str = 'node'
    restart: RestartPolicy = field(default_factory=RestartPolicy)
    required: bool = False
    ready: dict = field(default_factory=dict)

    def ros_args(self) -> list:
        """``--ros-args`` part of the command line: namespace, parameter files, parameters."""
        args = ['--ros-args', '-r', f'__ns:={self.namespace}']
        for f in self.params_files:
            args += ['--params-file', str(f)]
        for k, v in self.all_parameters().items():
            args += ['-p', f'{k}:={format_param(v)}']
        return args

    def all_parameters(self) -> dict:
        return {**self.parameters, 'use_sim_time': self.use_sim_time}

    def command(self, executable_path) -> list:
        return [str(executable_path), *[str(a) for a in self.arguments], *self.ros_args()]


@dataclass
class Step:
    command: str
    args: dict = field(default_factory=dict)
    until: tuple = ()            # Mission Control states that end the step
    inspections: int = 0         # and at least this many more inspection samples
    timeout: float = 30.0        # sim seconds (per try)
    always: bool = False
    target_tolerance: float | None = None   # |estimated height - args.height| allowed at the end
    retries: int = 0             # sends again when Mission Control stops short of the target


@dataclass
class Plan:
    scenario: str
    description: str
    namespace: str
    duration: float
    arguments: dict
    values: dict
    nodes: list
    mission: list
    settable: dict = field(default_factory=dict)    # --set name -> (ValueSpec, value in this plan)

    def node(self, name: str) -> NodeSpec:
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(name)

    def commands(self, names, parameters: dict | None = None) -> list:
        """``(name, command)`` of the nodes ``names``, in the graph's start order, as the runner and the
        launch file start them; ``parameters`` (``{node: {parameter: value}}``) over the graph's, for
        starting a part of the graph with a few changes (tests, benchmarks)."""
        names = list(names)
        unknown = set(names) - {n.name for n in self.nodes}
        if unknown:
            raise GraphError(f'scenario {self.scenario}: no node {", ".join(sorted(unknown))} in the plan')
        out = []
        for n in self.nodes:
            if n.name in names:
                n.parameters.update((parameters or {}).get(n.name, {}))
                out.append((n.name, n.command(executable_path(n.package, n.executable))))
        return out


def format_param(v) -> str:
    """A parameter value as rcl's ``-p name:=value`` parses it (YAML)."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ('.nan' if math.isnan(v) else ('.inf' if v > 0 else '-.inf'))
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(format_param(x) for x in v) + ']'
    return str(v)


def parse_value(text: str):
    """A command-line ``--set name=value`` value: YAML scalars (true, 1.5, ...), else the string."""
    import yaml
    try:
        v = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return v if isinstance(v, (bool, int, float, str, list)) else text


def source_graph_path() -> pathlib.Path:
    return pathlib.Path(__file__).resolve().parents[1] / 'config' / 'graph.yaml'


def package_prefix(package: str) -> pathlib.Path | None:
    """The install prefix of a package from AMENT_PREFIX_PATH (ament_index_python's rule), or None."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and (pathlib.Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
                       / package).exists():
            return pathlib.Path(prefix)
    return None


def default_graph_path() -> pathlib.Path:
    """The installed graph.yaml (share/kamanbare_bringup/config), else the one in the source tree."""
    prefix = package_prefix(PACKAGE)
    if prefix is not None:
        cand = prefix / 'share' / PACKAGE / 'config' / 'graph.yaml'
        if cand.is_file():
            return cand
    return source_graph_path()


def share_file(spec: str) -> pathlib.Path:
    """'<package>/<path>' -> <prefix>/share/<package>/<path>; GraphError when it does not exist."""
    package, _, rel = spec.partition('/')
    if not rel:
        raise GraphError(f'params_files entry {spec!r} must be <package>/<path in its share directory>')
    prefix = package_prefix(package)
    if prefix is None:
        raise GraphError(f'package {package} not found on AMENT_PREFIX_PATH (source the workspace: '
                         '. scripts/env.sh, or run scripts/setup)')
    path = prefix / 'share' / package / rel
    if not path.is_file():
        raise GraphError(f'{spec}: {path} does not exist (rebuild: scripts/setup)')
    return path


def executable_path(package: str, executable: str) -> pathlib.Path:
    """<prefix>/lib/<package>/<executable>, what ``ros2 run <package> <executable>`` runs."""
    prefix = package_prefix(package)
    if prefix is None:
        raise GraphError(f'package {package} not found on AMENT_PREFIX_PATH (. scripts/env.sh or scripts/setup)')
    path = prefix / 'lib' / package / executable
    if not path.exists():
        raise GraphError(f'{path} is missing (rebuild: scripts/setup)')
    return path


def mission_dirs() -> list:
    """Where mission files are looked for: the installed share of Mission Control's package (ament
    index), else the source tree beside this package."""
    dirs = []
    prefix = package_prefix(MISSION_PACKAGE)
    if prefix is not None:
        dirs.append(prefix / 'share' / MISSION_PACKAGE / 'missions')
    dirs.append(pathlib.Path(__file__).resolve().parents[2] / MISSION_PACKAGE / 'missions')
    return dirs


def mission_path(name: str) -> pathlib.Path:
    """The file of the mission called ``name``; GraphError naming the directories when there is none."""
    if not isinstance(name, str) or not _MISSION_NAME.fullmatch(name):
        raise GraphError(f'mission name {name!r}: letters, digits, _ and - only')
    dirs = mission_dirs()
    for d in dirs:
        if (d / f'{name}.yaml').is_file():
            return d / f'{name}.yaml'
    known = sorted({f.stem for d in dirs if d.is_dir() for f in d.glob('*.yaml')})
    raise GraphError(f'no mission file {name}.yaml in {", ".join(str(d) for d in dirs)} (have: {", ".join(known)})')


def load_mission(name: str):
    """A mission file's ``mission`` (steps or a template), checked: its keys, and that ``uses`` lists
    exactly the placeholders it takes."""
    import yaml
    path = mission_path(name)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise GraphError(f'{path}: {e}') from None
    if not isinstance(data, dict) or 'mission' not in data or set(data) - MISSION_FILE_KEYS:
        raise GraphError(f'{path}: a mission file is a mapping of mission and optionally {sorted(MISSION_FILE_KEYS)}')
    uses = data.get('uses', [])
    if not isinstance(uses, list) or set(uses) != placeholders(data['mission']):
        raise GraphError(f'{path}: uses {uses} but the mission takes {sorted(placeholders(data["mission"]))}')
    return data['mission']


def load_missions(data, where: str = 'graph'):
    """Replace every scenario's mission name by the mission of its file (in place)."""
    if not isinstance(data, dict) or not isinstance(data.get('scenarios'), dict):
        return data
    for sname, sc in data['scenarios'].items():
        if isinstance(sc, dict) and isinstance(sc.get('mission'), str):
            try:
                sc['mission'] = load_mission(sc['mission'])
            except GraphError as e:
                raise GraphError(f'{where}: scenario {sname}: {e}') from None
    return data


def load_graph(path=None) -> dict:
    """Read and check the graph file, with the mission files its scenarios name; GraphError names what
    is wrong."""
    import yaml
    path = pathlib.Path(path) if path else default_graph_path()
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise GraphError(f'{path}: {e}') from None
    load_missions(data, str(path))
    check_graph(data, str(path))
    return data


@dataclass(frozen=True)
class ValueSpec:
    """A settable name (an argument or a scenario value): its default, meaning, type and limits."""
    name: str
    default: object
    help: str
    type: str
    min: float | None = None
    max: float | None = None
    choices: tuple = ()

    def describe(self) -> str:
        limits = []
        if self.choices:
            limits.append(' | '.join(map(str, self.choices)))
        if self.min is not None or self.max is not None:
            limits.append(f'{"" if self.min is None else format_param(self.min) + " "}..'
                          f'{"" if self.max is None else " " + format_param(self.max)}')
        default = 'not set (the node\'s own default)' if self.default is None else format_param(self.default)
        return f'{self.help} ({self.type}{", " + "; ".join(limits) if limits else ""}; default {default})'

    def check(self, v):
        """``v`` converted to the spec's type; GraphError with a one-line reason otherwise."""
        bad = f'--set {self.name}={format_param(v) if v is not None else "null"}'
        kind = VALUE_TYPES[self.type]
        if kind is bool:
            if isinstance(v, str) and v.strip().lower() in ('true', 'false', 'yes', 'no', 'on', 'off', '1', '0'):
                v = _truthy(v)
            if not isinstance(v, bool):
                raise GraphError(f'{bad}: expected true or false ({self.help})')
        elif kind in (int, float):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise GraphError(f'{bad}: expected a number ({self.help})')
            if kind is int:
                if not float(v).is_integer():
                    raise GraphError(f'{bad}: expected a whole number ({self.help})')
                v = int(v)
            else:
                v = float(v)
            if not math.isfinite(v):
                raise GraphError(f'{bad}: expected a finite number ({self.help})')
            if self.min is not None and v < self.min:
                raise GraphError(f'{bad}: below the minimum {self.min:g} ({self.help})')
            if self.max is not None and v > self.max:
                raise GraphError(f'{bad}: above the maximum {self.max:g} ({self.help})')
        else:
            if not isinstance(v, str):
                v = format_param(v)
        if self.choices and v not in self.choices:
            raise GraphError(f'{bad}: expected one of {", ".join(map(str, self.choices))} ({self.help})')
        return v


def _spec(name: str, raw, default=None, where: str = 'graph') -> ValueSpec:
    if isinstance(raw, str):
        raw = {'help': raw}
    if not isinstance(raw, dict) or set(raw) - VALUE_KEYS or not isinstance(raw.get('help'), str):
        raise GraphError(f'{where}: {name} must be a mapping with a help text and only {sorted(VALUE_KEYS)}')
    default = raw.get('default', default)
    kind = raw.get('type')
    if kind is None:
        kind = next((k for k, t in VALUE_TYPES.items() if type(default) is t), None)   # noqa: E721 - bool vs int
    if kind not in VALUE_TYPES:
        raise GraphError(f'{where}: {name} needs a type (one of {sorted(VALUE_TYPES)})')
    spec = ValueSpec(name, default, raw['help'], kind, raw.get('min'), raw.get('max'), tuple(raw.get('choices') or ()))
    if default is not None:
        try:
            spec.check(default)
        except GraphError as e:
            raise GraphError(f'{where}: the default of {e}') from None
    return spec


def value_specs(graph: dict, where: str = 'graph') -> dict:
    """name -> ValueSpec of every argument and scenario value (``--set`` names)."""
    specs = {}
    helps = graph.get('argument_help') or {}
    for name, default in (graph.get('arguments') or {}).items():
        if name not in helps:
            raise GraphError(f'{where}: argument {name} has no argument_help entry')
        specs[name] = _spec(name, helps[name], default, where)
    for name, raw in (graph.get('values') or {}).items():
        if name in specs:
            raise GraphError(f'{where}: {name} is both an argument and a value')
        specs[name] = _spec(name, raw, None, where)
    return specs


def placeholders(obj) -> set:
    """The {name} placeholders used anywhere in a nested structure."""
    if isinstance(obj, str):
        return set(_PLACEHOLDER.findall(obj))
    if isinstance(obj, dict):
        return set().union(set(), *(placeholders(v) for v in obj.values()))
    if isinstance(obj, (list, tuple)):
        return set().union(set(), *(placeholders(v) for v in obj))
    return set()


def check_graph(data, where: str = 'graph'):
    if not isinstance(data, dict):
        raise GraphError(f'{where}: the top level must be a mapping')
    nodes = data.get('nodes')
    if not isinstance(nodes, list) or not nodes:
        raise GraphError(f'{where}: nodes must be a non-empty list')
    seen = set()
    for i, n in enumerate(nodes):
        if not isinstance(n, dict):
            raise GraphError(f'{where}: nodes[{i}] must be a mapping')
        for key in ('name', 'package', 'executable'):
            if not isinstance(n.get(key), str) or not n[key]:
                raise GraphError(f'{where}: nodes[{i}] needs a {key}')
        name = n['name']
        unknown = set(n) - NODE_KEYS
        if unknown:
            raise GraphError(f'{where}: node {name}: unknown keys {sorted(unknown)}')
        if name in seen:
            raise GraphError(f'{where}: node {name} appears twice')
        seen.add(name)
        if n.get('role', 'node') not in ROLES:
            raise GraphError(f'{where}: node {name}: role must be one of {ROLES}')
        ready = n.get('ready', {})
        if not isinstance(ready, dict) or (ready and not set(ready) & set(READY_KINDS)):
            raise GraphError(f'{where}: node {name}: ready must name one of {READY_KINDS}')
        if 'topic' in ready and 'type' not in ready:
            raise GraphError(f'{where}: node {name}: a topic readiness check needs its type')
        for key in ('arguments', 'params_files'):
            if not isinstance(n.get(key, []), list):
                raise GraphError(f'{where}: node {name}: {key} must be a list')
        if not isinstance(n.get('parameters', {}), dict):
            raise GraphError(f'{where}: node {name}: parameters must be a mapping')
        try:
            RestartPolicy(n.get('restart', 'never'), int(n.get('max_restarts', 3)), float(n.get('restart_delay', 1.0)))
        except GraphError as e:
            raise GraphError(f'{where}: node {name}: {e}') from None
    scenarios = data.get('scenarios', {})
    if not isinstance(scenarios, dict):
        raise GraphError(f'{where}: scenarios must be a mapping')
    for sname, sc in scenarios.items():
        if not isinstance(sc, dict):
            raise GraphError(f'{where}: scenario {sname} must be a mapping')
        for node in (sc.get('nodes') or {}):
            if node not in seen:
                raise GraphError(f'{where}: scenario {sname} overrides unknown node {node}')
        mission = sc.get('mission', [])
        if isinstance(mission, str):
            try:
                mission = load_mission(mission)
            except GraphError as e:
                raise GraphError(f'{where}: scenario {sname}: {e}') from None
        if isinstance(mission, list):
            for j, st in enumerate(mission):
                if not isinstance(st, dict) or 'command' not in st or set(st) - STEP_KEYS:
                    raise GraphError(f'{where}: scenario {sname} mission[{j}] must be a mapping with a command '
                                     f'and only {sorted(STEP_KEYS)}')
        elif not (isinstance(mission, dict) and mission.get('template') in TEMPLATES):
            raise GraphError(f'{where}: scenario {sname}: mission must be a mission file name, a list of steps '
                             f'or a template ({sorted(TEMPLATES)})')
    specs = value_specs(data, where)
    for sname, sc in scenarios.items():
        for section in ('arguments', 'values'):
            for k, v in (sc.get(section) or {}).items():
                if k not in specs:
                    raise GraphError(f'{where}: scenario {sname} {section}: {k} is not declared (values or arguments)')
                try:
                    specs[k].check(v)
                except GraphError as e:
                    raise GraphError(f'{where}: scenario {sname}: {e}') from None
    default = data.get('default_scenario')
    if default is not None and default not in scenarios:
        raise GraphError(f'{where}: default_scenario {default} is not a scenario')


def check_display(arguments: dict, environ=None):
    """GraphError when the ``gui`` argument is on and there is no X display for the PyBullet window."""
    environ = os.environ if environ is None else environ
    if _truthy(arguments.get('gui', False)) and not environ.get('DISPLAY'):
        raise GraphError('gui is true, but there is no display (DISPLAY is not set) for the PyBullet window: '
                         'run without it (gui:=false, or no --gui) or from a desktop session')


def substitute(value, env: dict):
    """Replace {name} placeholders; a value that is exactly one placeholder keeps its type."""
    if isinstance(value, str):
        m = _PLACEHOLDER.fullmatch(value)
        if m:
            if m.group(1) not in env:
                raise GraphError(f'unknown placeholder {{{m.group(1)}}}')
            return env[m.group(1)]

        def rep(mm):
            if mm.group(1) not in env:
                raise GraphError(f'unknown placeholder {{{mm.group(1)}}} in {value!r}')
            return format_param(env[mm.group(1)])
        return _PLACEHOLDER.sub(rep, value)
    if isinstance(value, list):
        return [substitute(v, env) for v in value]
    if isinstance(value, dict):
        return {k: substitute(v, env) for k, v in value.items()}
    return value


def _truthy(v) -> bool:
    if isinstance(v, str):
        return v.strip().lower() in ('1', 'true', 'yes', 'on')
    return bool(v)


def climb_inspect_descend(target_m: float, inspect_every_m: float, speed: float = 0.02,
                          timeout_per_m: float = 150.0, gait: str = 'walk', tolerance: float = 0.05,
                          retries: int = 3, descend_timeout_per_m: float = 1000.0, mount: bool = False,
                          mount_timeout: float = 120.0, dismount: bool = False) -> list:
    """Climb to ``target_m`` in stages of ``inspect_every_m``, inspecting at each stage, then descend to
    the ground and stop. Heights are Mission Control's estimate (gait odometry), from 0 at the start;
    a climb or descent that Mission Control holds more than ``tolerance`` short is sent again up to
    ``retries`` times. Time-outs in sim seconds: 10 + metres x ``timeout_per_m`` per climb stage,
    10 + ``target_m`` x ``descend_timeout_per_m`` for the descent (measured with the first climbing
    controller: about 0.018 m/s up, 0.001 m/s down). ``mount``: the robot starts on the ground and
    mounts first (``mount_timeout`` sim seconds); ``dismount``: it steps back onto the ground at the
    end (always run once the mount succeeded)."""
    target_m, every = float(target_m), float(inspect_every_m)
    if not target_m > 0:
        raise GraphError(f'climb_inspect_descend: target_m must be > 0, got {target_m}')
    if not every > 0:
        every = target_m
    stages = []
    h = every
    while h < target_m - 1e-9:
        stages.append(round(h, 6))
        h += every
    stages.append(target_m)
    steps = [Step('set_gait', {'gait': gait, 'speed': float(speed)}, timeout=5.0)]
    if mount:
        steps.append(Step('mount', {}, ('idle',), timeout=float(mount_timeout)))
    prev = 0.0
    for h in stages:
        steps.append(Step('climb_to', {'height': h}, ('holding',), timeout=10.0 + (h - prev) * timeout_per_m,
                          target_tolerance=tolerance, retries=retries))
        steps.append(Step('inspect', {}, ('holding',), inspections=1, timeout=15.0))
        prev = h
    steps.append(Step('descend', {'height': 0.0}, ('idle',), timeout=10.0 + target_m * descend_timeout_per_m,
                      always=True,
                      target_tolerance=tolerance, retries=retries))
    if dismount:
        steps.append(Step('dismount', {}, ('idle',), timeout=float(mount_timeout)))
    steps.append(Step('stop', {}, ('idle',), timeout=5.0, always=True))
    return steps


TEMPLATES = {'climb_inspect_descend': climb_inspect_descend}


def _mission(mission, env: dict) -> list:
    if isinstance(mission, str):
        mission = load_mission(mission)
    mission = substitute(mission, env)
    if isinstance(mission, dict):
        kwargs = {k: v for k, v in mission.items() if k != 'template'}
        try:
            return TEMPLATES[mission['template']](**kwargs)
        except TypeError as e:
            raise GraphError(f'mission template {mission["template"]}: {e}') from None
    steps = []
    for st in mission:
        until = st.get('until', ())
        steps.append(Step(command=st['command'], args=dict(st.get('args') or {}),
                          until=(until,) if isinstance(until, str) else tuple(until),
                          inspections=int(st.get('inspections', 0)), timeout=float(st.get('timeout', 30.0)),
                          always=bool(st.get('always', False)),
                          target_tolerance=(None if st.get('target_tolerance') is None
                                            else float(st['target_tolerance'])),
                          retries=int(st.get('retries', 0))))
    return steps


def resolve(graph: dict, scenario: str | None = None, overrides: dict | None = None, run_dir='.',
            namespace: str | None = None, resolve_files: bool = True) -> Plan:
    """The processes and the mission of one scenario with every placeholder filled in.

    ``overrides``: argument or value names -> values (the command line's ``--set``, --gui, ...).
    ``resolve_files``: look parameter files up on AMENT_PREFIX_PATH (False keeps '<package>/<path>').
    """
    scenarios = graph.get('scenarios', {})
    name = scenario or graph.get('default_scenario') or next(iter(scenarios), None)
    if name is None:
        sc = {}
        name = 'none'
    elif name not in scenarios:
        raise GraphError(f'unknown scenario {name!r}; have {sorted(scenarios)}')
    else:
        sc = scenarios[name]
    overrides = dict(overrides or {})
    specs = value_specs(graph)
    args = dict(graph.get('arguments') or {})
    args.update(sc.get('arguments') or {})
    values = {k: spec.default for k, spec in specs.items() if k not in args}
    values.update(sc.get('values') or {})
    used = used_values(graph, sc)
    for k, v in overrides.items():
        if k not in specs:
            raise GraphError(f'--set {k}: not an argument or a value (scripts/run --list shows them: '
                             f'{", ".join(sorted(specs))})')
        if k in args:
            args[k] = specs[k].check(v)
        elif k not in used:
            raise GraphError(f'--set {k}: scenario {name} does not use it (it uses '
                             f'{", ".join(sorted(used & set(specs)))})')
        else:
            values[k] = specs[k].check(v)
    ns = namespace or graph.get('namespace', '/kamanbare')
    if not ns.startswith('/'):
        ns = '/' + ns
    run_dir = str(run_dir)
    env = {**values, **args, 'run': run_dir, 'bag': os.path.join(run_dir, 'bag'), 'ns': ns}
    node_over = sc.get('nodes') or {}
    default_sim_time = bool(graph.get('use_sim_time', True))
    nodes = []
    for n in graph['nodes']:
        when = n.get('when')
        if when is not None and not _truthy(env.get(when, False)):
            continue
        params = dict(n.get('parameters') or {})
        params.update(node_over.get(n['name']) or {})
        params = {k: v for k, v in substitute(params, env).items() if v is not None}   # null: not passed
        files = [share_file(f) if resolve_files else f for f in n.get('params_files', [])]
        nodes.append(NodeSpec(
            name=n['name'], package=n['package'], executable=n['executable'], namespace=ns,
            arguments=[str(a) for a in substitute(n.get('arguments', []), env)], params_files=files,
            parameters=params, use_sim_time=bool(params.pop('use_sim_time', n.get('use_sim_time', default_sim_time))),
            role=n.get('role', 'node'),
            restart=RestartPolicy(n.get('restart', 'never'), int(n.get('max_restarts', 3)),
                                  float(n.get('restart_delay', 1.0))),
            required=bool(n.get('required', False)), ready=substitute(dict(n.get('ready') or {}), env)))
    return Plan(scenario=name, description=sc.get('description', ''), namespace=ns,
                duration=float(sc.get('duration', 0.0)), arguments=args,
                values={k: v for k, v in values.items() if k in used}, nodes=nodes,
                mission=_mission(sc.get('mission', []), env),
                settable={k: (specs[k], args[k] if k in args else values[k]) for k in specs if k in args or k in used})


def used_values(graph: dict, sc: dict) -> set:
    """The value names a scenario uses: placeholders of the graph's nodes, its node overrides and its mission."""
    return placeholders([[n.get('parameters'), n.get('arguments'), n.get('ready')] for n in graph.get('nodes', [])]
                        + [sc.get('nodes'), load_mission(sc['mission']) if isinstance(sc.get('mission'), str)
                           else sc.get('mission')])
