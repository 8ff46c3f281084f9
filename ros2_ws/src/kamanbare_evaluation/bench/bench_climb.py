"""Climbing speed: offline closed-loop runs (kamanbare_evaluation.offline, the sim's ground truth) of the
wall, the 0.25 m trunk and the 45 degree bark slope at two commanded speeds, and a descent of each.

Figures per run: the measured speed along the surface [m/s] and in body lengths per second, against
the commanded speed as baseline (ratio = measured / commanded: how closely the climb follows the
command), with the target >= 0.04 m/s (0.14 body lengths/s) of a useful climber; the descent's speed
against the climb's at the same command (target >= 0.8). A run that fell or stopped is reported as
such, not as a speed. Deterministic for a seed: the figures do not depend on the machine's load
(the wall time per run is printed as well).
Prints 'BENCH {json}' rows for scripts/bench.
"""

import json
import math
import pathlib
import sys
import time

from kamanbare_description.model import BODY

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT / 'ros2_ws' / 'src' / 'kamanbare_evaluation'))
BODY_LENGTH = BODY.x          # m, base_link box (kamanbare_description.model)
DURATION = 20.0               # sim s per run
START = 0.5                   # s of standing before the command
TARGET = 0.04                 # m/s
SCENARIOS = {'wall': 90.0, 'trunk': 90.0, 'slope45': 45.0}     # surface inclination [deg]


def along(r, incline_deg):
    """Distance gained along the surface [m] (height over the sine of its inclination)."""
    return r.climbed(2) / math.sin(math.radians(incline_deg))


def run(scenario, speed):
    from kamanbare_evaluation import offline
    t0 = time.perf_counter()
    r = offline.run(scenario, duration=DURATION, speed=speed, start_delay=START)
    v = along(r, SCENARIOS[scenario]) / (DURATION - START)
    report = r.status.get('support_report', '')
    return v, r.fell, report, time.perf_counter() - t0


def row(figure, value, unit, baseline, baseline_name, ratio, target, met):
    print('BENCH ' + json.dumps({'figure': figure, 'value': value, 'unit': unit, 'baseline': baseline,
                                 'baseline_name': baseline_name, 'ratio': ratio, 'target': target, 'met': met}),
          flush=True)


def main():
    for scenario in SCENARIOS:
        climbs = {}
        for speed in (0.05, 0.08):
            v, fell, report, wall = run(scenario, speed)
            note = ' (fell)' if fell else (' (stopped: support not found)' if report else '')
            print(f'{scenario} at {speed} m/s: {v:.4f} m/s{note}, {wall:.0f} s wall', flush=True)
            climbs[speed] = None if fell else v
            row(f'{scenario} climb at {speed:g} m/s{note}', None if fell else round(v, 4), 'm/s', speed,
                'commanded speed', None if fell else round(v / speed, 3), f'>= {TARGET} m/s',
                None if fell else v >= TARGET)
            if not fell:
                row(f'{scenario} climb at {speed:g} m/s, body lengths', round(v / BODY_LENGTH, 3), 'BL/s', None, '',
                    None, f'>= {TARGET / BODY_LENGTH:.2f} BL/s', v / BODY_LENGTH >= TARGET / BODY_LENGTH)
        v, fell, report, wall = run(scenario, -0.05)
        up = climbs[0.05]
        note = ' (fell)' if fell else (' (stopped: support not found)' if report else '')
        print(f'{scenario} descent at 0.05 m/s: {-v:.4f} m/s{note}, {wall:.0f} s wall', flush=True)
        ok = not fell and up is not None and up > 0
        row(f'{scenario} descent at 0.05 m/s{note}', None if fell else round(-v, 4), 'm/s',
            None if up is None else round(up, 4), 'climb at the same command',
            round(-v / up, 3) if ok else None, '>= 0.8x the climb', (-v / up >= 0.8) if ok else None)
    return 0


if __name__ == '__main__':
    sys.exit(main())
