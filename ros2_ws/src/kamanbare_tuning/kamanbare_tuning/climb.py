"""Gait and climbing parameters for climbing speed, subject to safety, by CMA-ES over offline runs.

A candidate is a set of general_control settings (``DEFAULT_FREE``: stance stride, duty factor,
the shortest gait period, claw settle time, touchdown reach speed, swing lift; or a chosen subset
of ``SPACE``, which also has the touchdown reach depth and the stretch-reflex gain).
It is evaluated by one offline run per scenario and seed (``kamanbare_tuning.sweep.run_case``, that
is ``kamanbare_evaluation.matrix.one``), all the runs of a generation mapped at once through the
execution layer (local processes or Ray). Its **score** is the mean speed along the surface over
those runs [m/s]; it is **feasible** when every run finished, had no fall
(``kamanbare_evaluation.metrics.falls``: the body dropping 0.10 m within 0.2 s) and never had fewer
than three claws gripping (``metrics.min_gripping_claws`` >= 3). CMA-ES minimises ``-score`` for a
feasible candidate and ``1 + falls + claw shortfalls + failed runs`` for one that is not, so any
feasible candidate beats every infeasible one.

The start (the controller's defaults, or ``--params``) is evaluated first and reported as
"before". Every run's row is appended to a journal (JSON lines, keyed by the whole case): a
repeated or resumed search with the same settings and seed asks CMA-ES for the same candidates and
takes their runs from the journal instead of running them again.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import json
import math
import pathlib
import sys

import numpy as np

# general_control parameter name -> (offline controller key, low, high)
SPACE = {
    'stride': ('stride', 0.04, 0.10),
    'foot_duty_factor': ('duty_factor', 0.76, 0.92),
    'min_period': ('min_period', 0.6, 2.0),
    'settle_time': ('settle_time', 0.02, 0.2),
    'reach_speed': ('reach_speed', 0.01, 0.08),
    'foot_lift': ('lift', 0.02, 0.05),
    # searched only when named in --free: a scenario may set its own (the trunk's reach_depth 0.025),
    # which a searched value replaces
    'reach_depth': ('reach_depth', 0.005, 0.04),
    'stretch_gain': ('stretch_gain', 0.0, 2.0),
}
DEFAULT_FREE = ('stride', 'foot_duty_factor', 'min_period', 'settle_time', 'reach_speed', 'foot_lift')
MIN_CLAWS = 3


@dataclass
class Evaluation:
    params: dict                 # general_control name -> value
    score: float                 # mean speed along the surface [m/s]
    feasible: bool
    cost: float
    rows: list = field(default_factory=list)

    def worst(self, key, fn=min):
        vals = [r[key] for r in self.rows if r.get(key) is not None]
        return fn(vals) if vals else None


def defaults() -> dict:
    """The controller's own value of every SPACE setting (its dataclass defaults)."""
    from .sweep import controller_fields
    fields = controller_fields()
    missing = [f'{name} ({key})' for name, (key, _lo, _hi) in SPACE.items() if key not in fields]
    if missing:
        raise ValueError(f'the controller has no setting for {", ".join(missing)}: this search space needs updating')
    return {name: float(fields[key]) for name, (key, _lo, _hi) in SPACE.items()}


def load_params(path) -> dict:
    """general_control settings from a ROS 2 parameter file (``/**`` or ``general_control``)."""
    import yaml
    data = yaml.safe_load(pathlib.Path(path).read_text()) or {}
    out = {}
    for key in ('/**', 'general_control', '/kamanbare/general_control', 'kamanbare/general_control'):
        out.update(((data.get(key) or {}).get('ros__parameters')) or {})
    if not out:
        raise ValueError(f'{path}: no ros__parameters under /** or general_control')
    return out


def to_controller(params: dict) -> dict:
    """general_control names -> the offline run's controller dict (ValueError for unknown names)."""
    from .sweep import RUN_SETTINGS, setting_name
    out = {}
    for name, value in params.items():
        key = SPACE[name][0] if name in SPACE else setting_name(name)
        if key in RUN_SETTINGS:
            raise ValueError(f'{name} is a run setting, not a controller parameter')
        out[key] = value
    return out


def score_rows(params: dict, rows: list) -> Evaluation:
    bad = sum(1 for r in rows if r.get('error'))
    ok = [r for r in rows if not r.get('error')]
    falls = sum(int(r['falls']) for r in ok)
    shortfall = sum(max(0, MIN_CLAWS - (r['min_gripping_claws'] if r['min_gripping_claws'] is not None else 0))
                    for r in ok)
    score = float(np.mean([r['speed_mps'] for r in ok])) if ok else math.nan
    feasible = bad == 0 and falls == 0 and shortfall == 0 and bool(ok)
    cost = -score if feasible else 1.0 + falls + shortfall + bad
    return Evaluation(dict(params), score, feasible, cost, rows)


class Journal:
    """Rows of finished runs, keyed by their case, kept in a JSON-lines file (None: in memory)."""

    def __init__(self, path=None):
        self.path = pathlib.Path(path) if path else None
        self.rows: dict = {}
        if self.path and self.path.exists():
            for line in self.path.read_text().splitlines():
                if line.strip():
                    rec = json.loads(line)
                    self.rows[rec['key']] = rec['row']

    @staticmethod
    def key(case: dict) -> str:
        return json.dumps(case, sort_keys=True)

    def get(self, case):
        return self.rows.get(self.key(case))

    def add(self, case, row):
        k = self.key(case)
        self.rows[k] = row
        if self.path:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, 'a') as fh:
                fh.write(json.dumps({'key': k, 'row': row}) + '\n')


@dataclass
class ClimbProblem:
    scenarios: tuple = ('wall', 'trunk')
    seeds: tuple = (0,)
    duration: float = 8.0
    speed: float = 0.05
    names: tuple = DEFAULT_FREE
    base: dict = field(default_factory=dict)     # fixed general_control settings under the search

    def validate(self):
        unknown = [n for n in self.names if n not in SPACE]
        if unknown or not self.names:
            raise ValueError(f'free settings must be among {", ".join(SPACE)}, got {list(self.names)}')
        to_controller(self.base)
        defaults()
        from .sweep import make_cases
        make_cases(self.scenarios, self.seeds, duration=self.duration)
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f'speed must be > 0 m/s (climbing), got {self.speed}')

    def decode(self, x) -> dict:
        out = {}
        for name, xi in zip(self.names, x):
            _key, lo, hi = SPACE[name]
            out[name] = round(lo + min(max(float(xi), 0.0), 1.0) * (hi - lo), 5)
        return out

    def encode(self, params: dict) -> np.ndarray:
        return np.array([(min(max(params[n], SPACE[n][1]), SPACE[n][2]) - SPACE[n][1]) / (SPACE[n][2] - SPACE[n][1])
                         for n in self.names])

    def cases(self, params: dict) -> list:
        from .sweep import make_cases
        fixed = to_controller({**self.base, **params})
        fixed['speed'] = self.speed
        return make_cases(self.scenarios, self.seeds, duration=self.duration, fixed=fixed)


def evaluate(problem: ClimbProblem, candidates: list, executor, journal: Journal | None = None,
             progress: bool = True) -> list:
    """[Evaluation] of candidate parameter dicts; every run not in the journal goes through ``executor``."""
    from .sweep import run_sweep
    journal = journal or Journal()
    per = [problem.cases(p) for p in candidates]
    todo, seen = [], set()
    for cs in per:
        for c in cs:
            k = Journal.key(c)
            if journal.get(c) is None and k not in seen:
                seen.add(k)
                todo.append(c)
    if todo:
        for case, row in zip(todo, run_sweep(todo, executor, progress=progress)):
            journal.add(case, row)
    return [score_rows({**problem.base, **p}, [journal.get(c) for c in cs]) for p, cs in zip(candidates, per)]


@dataclass
class ClimbResult:
    before: Evaluation
    best: Evaluation
    evaluations: int
    history: list
    check: tuple | None = None     # (seeds, before, best) re-evaluated on seeds the search did not use


def check(result: ClimbResult, problem: ClimbProblem, seeds, executor, journal: Journal | None = None,
          progress: bool = True) -> ClimbResult:
    """Evaluate the start and the best set again on other ``seeds`` (the search's own seeds may flatter it)."""
    other = replace(problem, seeds=tuple(seeds))
    other.validate()
    names = problem.names
    before, best = evaluate(other, [{n: result.before.params[n] for n in names},
                                    {n: result.best.params[n] for n in names}], executor, journal, progress)
    result.check = (tuple(seeds), before, best)
    return result


def tune(problem: ClimbProblem, executor, budget: int = 12, popsize: int = 6, sigma0: float = 0.25, seed: int = 1,
         journal: Journal | None = None, log=None, progress: bool = True) -> ClimbResult:
    """CMA-ES over ``problem.names`` for ``budget`` candidates (the start counts as one)."""
    import cma
    problem.validate()
    if budget < 1 + popsize:
        raise ValueError(f'budget must cover the start and one generation: at least {1 + popsize}, got {budget}')
    if popsize < 2:
        raise ValueError('popsize must be >= 2')
    start = {**defaults(), **{k: float(v) for k, v in problem.base.items() if k in SPACE}}
    start = {n: start[n] for n in problem.names}
    journal = journal or Journal()
    before = evaluate(problem, [start], executor, journal, progress)[0]
    if log:
        log(f'start: score {before.score:+.4f} m/s, feasible {before.feasible}')
    best, history, evals = before, [before.cost], 1
    x0 = problem.encode(start)
    if len(x0) == 1:
        xs = [[x] for x in np.linspace(0.0, 1.0, budget - 1)]
        for ev in evaluate(problem, [problem.decode(x) for x in xs], executor, journal, progress):
            best = ev if ev.cost < best.cost else best
        return ClimbResult(before, best, budget, [best.cost])
    es = cma.CMAEvolutionStrategy(x0, sigma0, {'bounds': [0.0, 1.0], 'popsize': popsize, 'seed': seed,
                                               'verbose': -9})
    while evals + popsize <= budget and not es.stop():
        xs = es.ask()
        cands = [problem.decode(x) for x in xs]
        evs = evaluate(problem, cands, executor, journal, progress)
        es.tell(xs, [e.cost for e in evs])
        evals += len(evs)
        for e in evs:
            if e.cost < best.cost:
                best = e
        history.append(best.cost)
        if log:
            log(f'generation {len(history) - 1}: {evals} candidates, best score {best.score:+.4f} m/s '
                f'(feasible {best.feasible})')
    return ClimbResult(before, best, evals, history)


def table(result: ClimbResult, problem: ClimbProblem) -> str:
    """Before/after: one summary row per set (and per set on the check seeds), then every run."""
    names = list(problem.names)
    groups = [('', result.before, result.best)]
    if result.check:
        seeds, b, a = result.check
        groups.append((f', check seeds {", ".join(map(str, seeds))}', b, a))
    head = ['set', *names, 'mean speed [m/s]', 'body lengths/s', 'falls', 'fewest claws', 'slips', 'feasible']
    out = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for tag, before, after in groups:
        for label, ev in ((f'before (defaults){tag}', before), (f'after (tuned){tag}', after)):
            falls = sum(r['falls'] for r in ev.rows if r.get('falls') is not None)
            out.append(f'| {label} | ' + ' | '.join(f'{ev.params[n]:g}' for n in names)
                       + f' | {ev.score:+.4f} | {ev.score / 0.28:+.3f} | {falls} | {ev.worst("min_gripping_claws")} | '
                       f'{sum(r["slips"] or 0 for r in ev.rows)} | {"yes" if ev.feasible else "no"} |')
    for _tag, before, after in groups:
        out.append('')
        out.append('| run | before [m/s] | after [m/s] |')
        out.append('|---|---|---|')
        for rb, ra in zip(before.rows, after.rows):
            cell = lambda r: ('failed' if r['error'] else  # noqa: E731
                              f'{r["speed_mps"]:+.4f} ({r["min_gripping_claws"]} claws, {r["falls"]} falls)')
            out.append(f'| {rb["scenario"]} seed {rb["seed"]} | {cell(rb)} | {cell(ra)} |')
    return '\n'.join(out)


def params_yaml(result: ClimbResult, problem: ClimbProblem, command: str) -> str:
    ev = result.best
    lines = ['# general_control parameters for climbing, found by:', f'#   {command}',
             f'# evaluated by offline runs of {problem.duration:g} s at a {problem.speed:g} m/s command on '
             f'{", ".join(problem.scenarios)}, seeds {", ".join(map(str, problem.seeds))}:',
             f'#   mean speed along the surface {ev.score:+.4f} m/s (defaults {result.before.score:+.4f}), '
             f'falls 0, fewest gripping claws {ev.worst("min_gripping_claws")}' if ev.feasible else
             '#   NOT FEASIBLE: no candidate met the safety constraints',
             *([f'#   on seeds {", ".join(map(str, result.check[0]))} (not used by the search): '
                f'{result.check[2].score:+.4f} m/s (defaults {result.check[1].score:+.4f}), '
                f'feasible: {"yes" if result.check[2].feasible else "NO"}'] if result.check else []),
             '# Use: ros2 run kamanbare_general_control general_control --ros-args --params-file <this file>',
             '#      scripts/sweep --params <this file> ...; kamanbare-tune climb --params <this file> (start from it)',
             '/**:', '  ros__parameters:']
    for name in problem.names:
        lines.append(f'    {name}: {ev.params[name]:g}')
    for name, value in problem.base.items():
        if name not in problem.names:
            lines.append(f'    {name}: {value}')
    return '\n'.join(lines) + '\n'


def add_arguments(p):
    p.add_argument('--scenarios', nargs='+', default=['wall', 'trunk'], help='offline scenarios (default wall trunk)')
    p.add_argument('--seeds', nargs='+', type=int, default=[0], help='seeds (default 0)')
    p.add_argument('--duration', type=float, default=8.0, help='sim seconds per run (default 8: short)')
    p.add_argument('--speed', type=float, default=0.05, help='commanded climbing speed [m/s] (default 0.05)')
    p.add_argument('--free', nargs='+', choices=list(SPACE), default=list(DEFAULT_FREE),
                   help=f'settings to search (default {" ".join(DEFAULT_FREE)})')
    p.add_argument('--params', metavar='YAML', help='start from (and keep fixed what is not free) this '
                                                    'general_control parameter file')
    p.add_argument('--budget', type=int, default=13, help='candidates, the start included (default 13)')
    p.add_argument('--popsize', type=int, default=6, help='candidates per generation (default 6)')
    p.add_argument('--seed', type=int, default=1, help='CMA-ES seed (default 1)')
    p.add_argument('--check-seeds', nargs='+', type=int, default=[],
                   help='evaluate the start and the best set again on these seeds (not used by the search)')
    p.add_argument('--jobs', type=int, default=None, help='local worker processes (default: the cores)')
    p.add_argument('--ray', metavar='ADDRESS', help="run on Ray: 'auto', a cluster address, or local:N")
    p.add_argument('--journal', metavar='JSONL', help='journal of finished runs: resume / reuse (default: '
                                                      '<--out>.runs.jsonl, or none without --out)')
    p.add_argument('--out', metavar='YAML', help='write the best set as a general_control parameter file')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')


def run_cli(args, argv) -> int:
    import shlex

    from .execution import make_executor
    base = {k: v for k, v in load_params(args.params).items()} if args.params else {}
    problem = ClimbProblem(tuple(args.scenarios), tuple(args.seeds), args.duration, args.speed, tuple(args.free), base)
    journal = Journal(args.journal or (args.out + '.runs.jsonl' if args.out else None))
    with make_executor(args.ray, args.jobs) as ex:
        print(f'kamanbare-tune climb: {args.budget} candidates x {len(args.scenarios) * len(args.seeds)} offline runs '
              f'of {args.duration:g} s on {ex.name}', flush=True)
        result = tune(problem, ex, args.budget, args.popsize, seed=args.seed, journal=journal,
                      log=lambda m: print(m, flush=True), progress=not args.no_progress)
        if args.check_seeds:
            check(result, problem, args.check_seeds, ex, journal, progress=not args.no_progress)
    print(table(result, problem))
    if args.out:
        command = 'kamanbare-tune ' + ' '.join(shlex.quote(a) for a in argv)
        pathlib.Path(args.out).write_text(params_yaml(result, problem, command))
        print(f'wrote {args.out}')
    if not result.best.feasible:
        print('warning: no candidate met the safety constraints (falls 0, >= 3 claws gripping)', file=sys.stderr)
        return 1
    return 0

