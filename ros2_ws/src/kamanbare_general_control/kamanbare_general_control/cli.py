"""kamanbare-cpg: run the paper's CPG offline, print what it did, write CSV and plots.

Also ``ros2 run kamanbare_general_control cpg``. Example (the paper's Fig. 22 and 23)::

    kamanbare-cpg --preset paper-tuned --duration 20 --init paper --plot tuned.png
"""

from __future__ import annotations

import argparse
import csv
import sys

import numpy as np

from . import theory
from .analysis import analyse
from .matsuoka import METHODS
from .network import GAITS, LEGS, PRESETS, QuadrupedCpg, outputs


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not (value > 0.0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f'{text!r} must be a positive number')
    return value


def _nonneg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not (value >= 0.0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f'{text!r} must be a number >= 0')
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='kamanbare-cpg',
        description="Simulate the Kamanbare CPG (the paper's 8-neuron Matsuoka network) offline.")
    p.add_argument('--preset', choices=sorted(PRESETS), default='paper-tuned',
                   help='parameter set (default: paper-tuned)')
    for name, help_ in (('tr', 'rise time constant Tr [s]'), ('ta', 'adaptation time constant Ta [s]')):
        p.add_argument(f'--{name}', type=_positive, help=f'override {help_}')
    for name, help_ in (('b', 'adaptation constant b'), ('u0', 'tonic drive u0'),
                        ('a', 'intra-oscillator inhibition a (weight -a)'),
                        ('c', 'inter-oscillator inhibition c (weight -c)')):
        p.add_argument(f'--{name}', type=_nonneg, help=f'override {help_}')
    p.add_argument('--duration', type=_positive, default=20.0, help='simulated time [s] (default 20)')
    p.add_argument('--dt', type=_positive, default=0.001, help='integration step [s] (default 0.001)')
    p.add_argument('--method', choices=METHODS, default='rk4', help='integrator (default rk4)')
    p.add_argument('--gait', choices=sorted(GAITS), default='walk', help='phase pattern (default walk)')
    p.add_argument('--init', choices=('phase', 'paper', 'random'), default='phase',
                   help="initial state: 'phase' starts on the gait's limit cycle (no transient), "
                        "'paper' from constant integrator states as in the paper, 'random' from --seed")
    p.add_argument('--seed', type=int, default=0, help="seed for --init random")
    p.add_argument('--csv', metavar='PATH', help='write t, H1..H4, u1..u8, v1..v8')
    p.add_argument('--plot', metavar='PATH', help='write a PNG: H_k against time and the u-v phase plot')
    return p


def run(args) -> int:
    config = PRESETS[args.preset]
    overrides = {k: getattr(args, k) for k in ('tr', 'ta', 'b', 'u0', 'a', 'c') if getattr(args, k) is not None}
    config = config.with_(**overrides)
    if args.dt > args.duration:
        print('kamanbare-cpg: error: --dt must not exceed --duration', file=sys.stderr)
        return 2
    ok, why = theory.oscillation_condition(config.tr, config.ta, config.b, config.a)
    if not ok:
        print(f'warning: a lone oscillator with these parameters cannot oscillate: {why}. '
              'The coupled network may still oscillate, or stay still.', file=sys.stderr)
    try:
        cpg = QuadrupedCpg(config, args.gait, method=args.method, init=args.init, seed=args.seed)
    except RuntimeError as exc:
        print(f'warning: {exc}; starting from the paper-like state instead', file=sys.stderr)
        cpg = QuadrupedCpg(config, args.gait, method=args.method, init='paper')
    t, U, V = cpg.net.simulate(args.duration, args.dt)
    H = outputs(U)
    if not np.all(np.isfinite(U)):
        print('error: the integration diverged (NaN/inf); use a smaller --dt or --method rk4', file=sys.stderr)
        return 1
    result = analyse(t, H)
    print(f'kamanbare-cpg: preset {args.preset}, gait {args.gait}, init {args.init}, '
          f'{args.method} dt {args.dt:g} s, {args.duration:g} s')
    print(f'parameters     Tr {config.tr:g} s  Ta {config.ta:g} s  b {config.b:g}  u0 {config.u0:g}  '
          f'a {config.a:g}  c {config.c:g}')
    approx = theory.period(config.tr, config.ta, config.b, config.a)
    print(f'single-oscillator period (Matsuoka 2011 approximation) {approx:.4f} s')
    print(result.summary(LEGS))
    if not result.oscillating:
        print('warning: the network did not oscillate with these parameters', file=sys.stderr)
    if args.csv:
        with open(args.csv, 'w', newline='') as fh:
            w = csv.writer(fh)
            w.writerow(['t'] + [f'H{k}' for k in range(1, 5)] + [f'u{i}' for i in range(1, 9)]
                       + [f'v{i}' for i in range(1, 9)])
            for row in np.column_stack([t, H, U, V]):
                w.writerow([f'{x:.9g}' for x in row])
        print(f'wrote {args.csv} ({len(t)} rows)')
    if args.plot:
        from .plotting import plot_cpg
        title = f'{args.preset}, {args.gait}, init {args.init}'
        plot_cpg(t, H, U, V, args.plot, title=title, transient=result.transient_time)
        print(f'wrote {args.plot}')
    return 0


def main(argv=None) -> int:
    try:
        from rclpy.utilities import remove_ros_args
        argv = remove_ros_args(sys.argv if argv is None else ['kamanbare-cpg'] + list(argv))[1:]
    except ImportError:  # pragma: no cover - the CLI works without ROS
        argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (OSError, ValueError) as exc:
        print(f'kamanbare-cpg: error: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
