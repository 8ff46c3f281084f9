"""kamanbare-tune: optimise the CPG (``cpg``) or the climbing gait (``climb``).

    kamanbare-tune cpg --period 2.064 --amplitude 0.311 --lags 0,0.75,0.5,0.25 --plot tune-cpg.png
    kamanbare-tune cpg --period 1.5 --amplitude 0.4 --gait trot --free tr ta u0 c --transient 1.0
    kamanbare-tune climb --scenarios wall trunk --seeds 0 --duration 8 --budget 12 --out climb.yaml
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys

from kamanbare_general_control.network import GAITS, PRESETS


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not (value > 0.0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f'{text!r} must be a positive number')
    return value


def _nonneg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not (value >= 0.0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f'{text!r} must be a number >= 0')
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'{text!r} must be >= 1')
    return value


def build_parser() -> argparse.ArgumentParser:
    from .batch import PARAM_NAMES
    p = argparse.ArgumentParser(prog='kamanbare-tune', description=__doc__.split('\n')[0])
    sub = p.add_subparsers(dest='command', required=True)
    c = sub.add_parser('cpg', help='Matsuoka parameters for a wanted period, amplitude, gait and transient (CMA-ES)')
    c.add_argument('--period', type=_positive, required=True, help='target period [s]')
    c.add_argument('--amplitude', type=_positive, required=True, help='target amplitude of every H_k')
    c.add_argument('--gait', choices=sorted(GAITS), default='walk',
                   help='coupling pattern of the network, and the target phase lags unless --lags (default walk)')
    c.add_argument('--lags', help='target phase lags: a gait name or 4 numbers LEG1..LEG4 in cycles behind LEG1 '
                                  '(e.g. 0,0.75,0.5,0.25)')
    c.add_argument('--transient', type=_nonneg, help='largest acceptable transient [s] (default: as short as possible)')
    c.add_argument('--free', nargs='+', choices=PARAM_NAMES, default=list(PARAM_NAMES),
                   help='parameters to search (default all); the others keep the --start values')
    c.add_argument('--start', choices=sorted(PRESETS), default='paper-tuned', help='start set (default paper-tuned)')
    c.add_argument('--budget', type=_count, default=480, help='candidate evaluations (default 480)')
    c.add_argument('--popsize', type=_count, default=16, help='candidates per generation, one batch (default 16)')
    c.add_argument('--seed', type=int, default=1, help='CMA-ES seed (default 1)')
    c.add_argument('--duration', type=_positive, help='simulated time per candidate [s] (default from the period)')
    c.add_argument('--dt', type=_positive, default=2e-3, help='integration step during the search [s] (default '
                                                             '0.002; the result is measured at 0.001)')
    c.add_argument('--jobs', type=_count, default=1, help='split each generation over this many local processes '
                                                         '(default 1: one batch in this process)')
    c.add_argument('--ray', metavar='ADDRESS', help="split each generation over a Ray cluster: 'auto', an address, "
                                                    'or local:N')
    c.add_argument('--plot', metavar='PNG', help='figure: outputs of the tuned set and the paper-tuned set')
    c.add_argument('--out', metavar='YAML', help='write the result as a general_control parameter file')
    c.add_argument('--quiet', action='store_true', help='no per-generation lines')

    from .climb import add_arguments
    add_arguments(sub.add_parser('climb', help='gait and climbing parameters for climbing speed, safely '
                                               '(offline runs through the sweep layer)'))
    return p


def run_cpg(args, argv) -> int:
    from .cpg import CpgTarget, default_duration, parse_lags, tune
    from .cpg_report import compare, params_yaml, plot, table
    lags = parse_lags(args.lags) if args.lags else tuple(GAITS[args.gait])
    target = CpgTarget(args.period, args.amplitude, lags, args.transient, args.gait)
    target.validate()
    if args.budget < args.popsize and len(args.free) > 1:
        print(f'kamanbare-tune: error: --budget {args.budget} is less than one generation (--popsize '
              f'{args.popsize})', file=sys.stderr)
        return 2
    duration = args.duration or default_duration(target)
    log = None if args.quiet else (lambda m: print(m, flush=True))
    from .execution import make_executor
    with make_executor(args.ray, args.jobs) as ex:
        result = tune(target, PRESETS[args.start], args.free, args.budget, args.popsize, seed=args.seed, dt=args.dt,
                      duration=duration, log=log, executor=ex)
    rows, trace = compare(result.config, target, duration)
    print(f'kamanbare-tune cpg: {result.evaluations} candidates in {result.generations} generations '
          f'(batches of {args.popsize}), {duration:g} s simulated each, measured at dt 0.001 s from the '
          'paper-like start')
    print(table(rows, target))
    command = 'kamanbare-tune ' + ' '.join(shlex.quote(a) for a in argv)
    if args.plot:
        plot(rows, trace, args.plot, title=f'tuned for period {target.period:g} s, amplitude {target.amplitude:g}')
        print(f'wrote {args.plot}')
    if args.out:
        with open(args.out, 'w') as fh:
            fh.write(params_yaml(result.config, target, rows[0][2], command))
        print(f'wrote {args.out}')
    m = rows[0][2]
    if not m.oscillating:
        print('warning: the best set found does not oscillate; raise --budget or free more parameters',
              file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    try:
        if args.command == 'cpg':
            return run_cpg(args, argv)
        from .climb import run_cli
        return run_cli(args, argv)
    except (OSError, ValueError) as exc:
        print(f'kamanbare-tune: error: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
