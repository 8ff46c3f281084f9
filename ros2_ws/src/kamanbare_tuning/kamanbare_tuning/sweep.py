"""Offline scenario sweeps: scenarios x values x seeds, one table and plots.

    scripts/sweep --scenarios wall trunk --seeds 0 1 --vary speed=0.02,0.05 --vary stride=0.06,0.08
    scripts/sweep --scenarios wall --vary stride=0.06,0.08 --vary duty_factor=0.8,0.85 --zip --ray auto

Every case is one offline run, ``kamanbare_evaluation.matrix.one`` (``offline.run``: sim core + motor
boards + General Control in one process, deterministic for a seed, the speed command after 0.5 s),
which reports distance and speed along the surface, the sim's falls and fewest gripping claws
(``kamanbare_evaluation.metrics``), slips and a support stop. ``--vary NAME=V1,V2,...`` varies a run
setting (speed, turn, missing) or a controller setting: any field of the controller's
ControllerParams, FootPathParams (foot path and gait: stride, duty_factor, min_period, ...) or
ClawParams (settle_time, reach_speed, ...), ``mapping_<field>`` for LegMappingParams, and the
general_control parameter names foot_duty_factor and foot_lift. The varied values form a grid
(every combination) or, with ``--zip``, a list (the i-th value of each); ``--params FILE`` fixes
settings from a general_control parameter file (such as ``kamanbare-tune climb --out``). The cases run in parallel
processes (``--jobs``, default the machine's cores) or on a Ray cluster (``--ray auto``, an address,
or ``local:N`` for a private local instance).

Writes ``<out>/sweep.csv`` (and ``sweep.parquet`` when pyarrow is installed), ``<out>/sweep.png``
(mean speed and fewest gripping claws against the first varied value, per scenario) and prints
one summary table.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import itertools
import math
import os
import pathlib
import sys

RUN_SETTINGS = {'speed': 0.05, 'turn': 0.0, 'missing': 0.0}
# general_control parameter names whose offline controller key differs
NODE_ALIASES = {'foot_duty_factor': 'duty_factor', 'foot_lift': 'lift'}
RESULT_KEYS = ('distance_m', 'speed_mps', 'falls', 'min_gripping_claws', 'fell', 'slips', 'stopped', 'wall_time_s',
               'error')


def controller_fields() -> dict:
    """name -> default of every controller setting ``offline.run`` takes (its ``controller`` dict)."""
    from kamanbare_general_control.climbing import ClawParams, FootPathParams
    from kamanbare_general_control.controller import ControllerParams
    from kamanbare_general_control.legs import LegMappingParams
    out = {}
    for cls, prefix in ((ControllerParams, ''), (ClawParams, ''), (FootPathParams, ''), (LegMappingParams, 'mapping_')):
        for f in dataclasses.fields(cls):
            out[prefix + f.name] = f.default
    return out


def setting_name(name: str) -> str:
    """The offline key of a sweep/tuning setting name; ValueError for an unknown one."""
    key = NODE_ALIASES.get(name, name)
    if key in RUN_SETTINGS or key in controller_fields():
        return key
    known = sorted(set(RUN_SETTINGS) | set(controller_fields()) | set(NODE_ALIASES))
    raise ValueError(f'unknown setting {name!r}; known: {", ".join(known)}')


def parse_value(text: str):
    text = text.strip()
    low = text.lower()
    if low in ('true', 'false'):
        return low == 'true'
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        return text
    if not math.isfinite(value):
        raise ValueError(f'value {text!r} is not finite')
    return value


def parse_vary(items) -> dict:
    """['NAME=V1,V2', ...] -> {offline key: [values]}."""
    out = {}
    for item in items:
        name, sep, values = item.partition('=')
        if not sep or not name or not values:
            raise ValueError(f'--vary {item!r}: expected NAME=V1,V2,...')
        key = setting_name(name.strip())
        if key in out:
            raise ValueError(f'--vary {name}: given twice')
        out[key] = [parse_value(v) for v in values.split(',') if v.strip()]
        if not out[key]:
            raise ValueError(f'--vary {item!r}: no values')
    return out


def make_cases(scenarios, seeds, vary: dict | None = None, zipped: bool = False, duration: float = 10.0,
               fixed: dict | None = None) -> list:
    """Case dicts for ``matrix.one``: every scenario x value combination (or the zipped list) x seed."""
    from kamanbare_evaluation import offline
    bad = [s for s in scenarios if s not in offline.SCENARIOS]
    if bad:
        raise ValueError(f'unknown scenario(s) {bad}; known: {sorted(offline.SCENARIOS)}')
    if not duration > 0.5:
        raise ValueError('duration must be more than 0.5 s (the command starts after 0.5 s)')
    if not seeds:
        raise ValueError('at least one seed is needed')
    vary = dict(vary or {})
    names = list(vary)
    if zipped:
        lengths = {len(v) for v in vary.values()}
        if len(lengths) > 1:
            raise ValueError(f'--zip needs the same number of values for every --vary, got {sorted(lengths)}')
        combos = list(zip(*vary.values())) if vary else [()]
    else:
        combos = list(itertools.product(*vary.values())) if vary else [()]
    cases = []
    for sc in scenarios:
        for combo in combos:
            values = {**(fixed or {}), **dict(zip(names, combo))}
            run = {k: float(values.pop(k, RUN_SETTINGS[k])) for k in RUN_SETTINGS}
            for seed in seeds:
                cases.append({'scenario': sc, 'seed': int(seed), 'duration': float(duration), **run,
                              'controller': dict(values), 'values': dict(zip(names, combo))})
    return cases


def run_case(case: dict) -> dict:
    """One offline run (``kamanbare_evaluation.matrix.one``); the row of the result table."""
    from kamanbare_evaluation import matrix
    return matrix.one({k: v for k, v in case.items() if k != 'values'})


def run_sweep(cases: list, executor, progress: bool = True) -> list:
    """Rows: each case's settings and what its run measured (an ``error`` instead when it failed)."""
    from .execution import Failed
    results = executor.map(run_case, cases, progress=progress, desc='offline runs')
    rows = []
    for case, res in zip(cases, results):
        row = {'scenario': case['scenario'], 'seed': case['seed'], 'duration': case['duration'],
               'speed_cmd': case['speed'], 'turn': case['turn'], 'missing': case['missing']}
        row.update(case['controller'])
        row.update(case['values'])
        if isinstance(res, Failed):
            row.update({k: None for k in RESULT_KEYS})
            row['error'] = res.error.splitlines()[0]
        else:
            row.update({k: res.get(k) for k in RESULT_KEYS if k != 'error'})
            row['error'] = ''
        rows.append(row)
    return rows


def write_table(rows: list, out_dir) -> list:
    """sweep.csv (and sweep.parquet with pyarrow); returns the paths written."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols = []
    for r in rows:
        cols.extend(k for k in r if k not in cols)
    path = out / 'sweep.csv'
    with open(path, 'w', newline='') as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: ('' if r.get(k) is None else r.get(k)) for k in cols})
    written = [path]
    try:
        import pyarrow
        import pyarrow.parquet as pq
    except ImportError:
        return written
    table = pyarrow.Table.from_pylist([{k: r.get(k) for k in cols} for r in rows])
    pq.write_table(table, out / 'sweep.parquet')
    written.append(out / 'sweep.parquet')
    return written


def group_key(row: dict, varied) -> tuple:
    return (row['scenario'],) + tuple(row.get(k) for k in varied)


def summary(rows: list, varied) -> str:
    groups: dict = {}
    for r in rows:
        groups.setdefault(group_key(r, varied), []).append(r)
    head = ['scenario', *varied, 'runs', 'failed', 'no fall', 'fewest claws', 'slips', 'stopped', 'mean speed [m/s]']
    out = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for key, rs in groups.items():
        ok = [r for r in rs if not r['error']]
        grips = [r['min_gripping_claws'] for r in ok if r['min_gripping_claws'] is not None]
        speed = sum(r['speed_mps'] for r in ok) / len(ok) if ok else math.nan
        out.append('| ' + ' | '.join(str(k) for k in key) + f' | {len(rs)} | {len(rs) - len(ok)} | '
                   f'{sum(r["falls"] == 0 for r in ok)}/{len(ok)} | {min(grips) if grips else "–"} | '
                   f'{sum(r["slips"] for r in ok)} | {sum(bool(r["stopped"]) for r in ok)} | {speed:+.4f} |')
    return '\n'.join(out)


def plot(rows: list, varied, path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    scen = sorted({r['scenario'] for r in rows})
    ok = [r for r in rows if not r['error']]
    if varied and all(isinstance(r.get(varied[0]), (int, float)) for r in ok):
        x_name = varied[0]
        for sc in scen:
            xs = sorted({r[x_name] for r in ok if r['scenario'] == sc})
            sp = [[r['speed_mps'] for r in ok if r['scenario'] == sc and r[x_name] == x] for x in xs]
            gr = [[r['min_gripping_claws'] for r in ok if r['scenario'] == sc and r[x_name] == x
                   and r['min_gripping_claws'] is not None] for x in xs]
            a1.errorbar(xs, [np.mean(s) for s in sp], yerr=[np.std(s) for s in sp], marker='o', capsize=3, label=sc)
            a2.plot(xs, [min(g) if g else np.nan for g in gr], marker='s', label=sc)
        a1.set_xlabel(x_name)
        a2.set_xlabel(x_name)
    else:
        xs = np.arange(len(scen))
        a1.bar(xs, [np.mean([r['speed_mps'] for r in ok if r['scenario'] == sc] or [np.nan]) for sc in scen])
        a2.bar(xs, [min([r['min_gripping_claws'] for r in ok if r['scenario'] == sc
                         and r['min_gripping_claws'] is not None] or [np.nan]) for sc in scen])
        for a in (a1, a2):
            a.set_xticks(xs, scen)
    a1.set_ylabel('speed along the surface [m/s] (mean, std over seeds)')
    a2.set_ylabel('fewest claws gripping (over seeds)')
    a2.axhline(3, color='k', ls=':', lw=1)
    a2.set_ylim(-0.2, 4.2)
    a2.set_yticks(range(5))
    for a in (a1, a2):
        a.grid(alpha=0.3)
        if varied:
            a.legend(fontsize=8)
    fig.suptitle(f'offline sweep: {len(rows)} runs', fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='scripts/sweep', description=__doc__.split('\n')[0],
                                epilog='Settings --vary can change: ' + ', '.join(
                                    sorted(set(RUN_SETTINGS) | set(NODE_ALIASES))) + ' and the controller fields '
                                       '(see the module docstring).')
    p.add_argument('--scenarios', nargs='+', default=['wall'], help='offline scenarios (default wall)')
    p.add_argument('--seeds', nargs='+', type=int, default=[0], help='seeds (default 0)')
    p.add_argument('--vary', action='append', default=[], metavar='NAME=V1,V2,...', help='a varied setting')
    p.add_argument('--params', metavar='YAML', help='fixed controller settings from a general_control parameter '
                                                    'file (e.g. the one kamanbare-tune climb writes)')
    p.add_argument('--zip', action='store_true', help='pair the i-th values of every --vary instead of a grid')
    p.add_argument('--duration', type=float, default=10.0, help='sim seconds per run (default 10)')
    p.add_argument('--jobs', type=int, default=None, help='local worker processes (default: the cores)')
    p.add_argument('--ray', metavar='ADDRESS', help="run on Ray: 'auto', a cluster address, or local:N")
    p.add_argument('--out', default='runs/sweep', help='output folder (default runs/sweep)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from .execution import make_executor
    try:
        vary = parse_vary(args.vary)
        fixed = None
        if args.params:
            from .climb import load_params, to_controller
            fixed = to_controller(load_params(args.params))
        cases = make_cases(args.scenarios, args.seeds, vary, args.zip, args.duration, fixed)
        if args.jobs is not None and args.jobs < 1:
            raise ValueError('--jobs must be >= 1')
        with make_executor(args.ray, args.jobs) as ex:
            print(f'sweep: {len(cases)} offline runs of {args.duration:g} s on {ex.name}', flush=True)
            rows = run_sweep(cases, ex, progress=not args.no_progress)
    except ValueError as exc:
        print(f'scripts/sweep: error: {exc}', file=sys.stderr)
        return 2
    varied = list(vary)
    written = write_table(rows, args.out)
    plot(rows, varied, os.path.join(args.out, 'sweep.png'))
    print(summary(rows, varied))
    print('wrote ' + ', '.join(str(p) for p in written + [pathlib.Path(args.out) / 'sweep.png']))
    failed = [r for r in rows if r['error']]
    for r in failed[:5]:
        print(f'failed: {r["scenario"]} seed {r["seed"]}: {r["error"]}', file=sys.stderr)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
