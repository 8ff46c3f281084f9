"""Climbing scenario matrix: offline runs of scenarios x speeds x turns x seeds, one table.

    python -m kamanbare_evaluation.matrix --scenarios wall trunk --speeds 0.05 -0.05 --seeds 0 1 2
    python -m kamanbare_evaluation.matrix --scenarios wall --speeds 0.02 0.05 0.08 --turns 0 0.3 --json out.json
    python -m kamanbare_evaluation.matrix --scenarios wall --set surface_from=references --set max_stride=0.12

Each run is ``offline.run`` (sim core + motor boards + General Control in one process, lockstep,
deterministic for a seed) for ``--duration`` s of sim time, the command starting after 0.5 s (``--set
NAME=VALUE``, repeatable, changes a controller, foot path or claw setting for every run; it goes to
``offline.run`` as the case's ``controller`` dict); the
runs are spread over ``--jobs`` processes. Per group (scenario, speed, turn) the table gives the
runs that fell (fewer than two claws on the bark at some instant, sim ground truth), that stopped
with a support report, the fewest claws seen gripping, slips, and the mean distance along the
surface and speed, also in body lengths (0.28 m) per second.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import math
import os
import sys

from kamanbare_description.model import BODY

BODY_LENGTH = BODY.x  # m, the model's body box


def one(case: dict) -> dict:
    from kamanbare_evaluation import metrics, offline
    r = offline.run(case['scenario'], duration=case['duration'], speed=case['speed'], turn=case['turn'],
                    seed=case['seed'], missing=case['missing'], controller=case.get('controller'))
    moving = max(r.duration - 0.5, 1e-9)
    odom = [(t, *p, tuple(q)) for t, p, q in zip(r.t, r.pos, r.orn)]
    claws = [(t, {f'claw{k + 1}': float(g[k]) for k in range(4)}) for t, g in zip(r.t, r.gripping)]
    along = float(r.pos[-1, 2] - r.pos[0, 2])
    if case['scenario'] == 'slope45':
        along = along / math.sin(math.radians(45.0))
    return {**case, 'distance_m': round(along, 4), 'speed_mps': round(along / moving, 5), 'fell': bool(r.fell),
            'min_gripping': int(r.gripping.sum(axis=1).min()),
            'slips': sum(1 for e in r.events if e[2] == 'slip'),
            'stopped': r.status.get('support_report', ''), 'wall_time_s': round(r.wall_time, 1),
            'falls': len(metrics.falls(odom)), 'min_gripping_claws': metrics.min_gripping_claws(claws)}


def parse_settings(items) -> dict:
    """``NAME=VALUE`` strings to controller settings (numbers, true/false, or text), names checked
    against the controller, foot path and claw settings."""
    from dataclasses import fields

    from kamanbare_general_control.climbing import ClawParams, FootPathParams
    from kamanbare_general_control.controller import ControllerParams
    known = {f.name: f for cls in (ControllerParams, FootPathParams, ClawParams) for f in fields(cls)}
    out = {}
    for item in items or ():
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or not name:
            raise ValueError(f'--set wants NAME=VALUE, got {item!r}')
        if name not in known:
            raise ValueError(f'--set: unknown setting {name!r}')
        low = text.strip().lower()
        if low in ('true', 'false'):
            value = low == 'true'
        else:
            try:
                value = float(text)
            except ValueError:
                value = text.strip()
        out[name] = value
    return out


def table(rows: list) -> str:
    groups: dict = {}
    for r in rows:
        groups.setdefault((r['scenario'], r['speed'], r['turn'], r['missing']), []).append(r)
    out = ['| scenario | speed cmd [m/s] | yaw [rad/s] | missing | runs | no fall | stopped | fewest claws | slips '
           '| mean distance [m] | mean speed [m/s] | body lengths/s |',
           '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for (sc, sp, tu, mi), rs in groups.items():
        n = len(rs)
        d = sum(r['distance_m'] for r in rs) / n
        v = sum(r['speed_mps'] for r in rs) / n
        out.append(f"| {sc} | {sp:+.3f} | {tu:+.2f} | {mi:.0%} | {n} | {sum(not r['fell'] for r in rs)}/{n} "
                   f"| {sum(bool(r['stopped']) for r in rs)} | {min(r['min_gripping'] for r in rs)} "
                   f"| {sum(r['slips'] for r in rs)} | {d:+.3f} | {v:+.4f} | {v / BODY_LENGTH:+.3f} |")
    return '\n'.join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m kamanbare_evaluation.matrix', description=__doc__.split('\n')[0])
    ap.add_argument('--scenarios', nargs='+', default=['wall', 'trunk'])
    ap.add_argument('--speeds', nargs='+', type=float, default=[0.05, -0.05])
    ap.add_argument('--turns', nargs='+', type=float, default=[0.0])
    ap.add_argument('--seeds', nargs='+', type=int, default=[0, 1, 2])
    ap.add_argument('--missing', nargs='+', type=float, default=[0.0])
    ap.add_argument('--duration', type=float, default=20.0)
    ap.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    ap.add_argument('--json', help='also write every run to this file')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='a controller, foot path or claw setting for every run (repeatable)')
    a = ap.parse_args(argv)
    try:
        settings = parse_settings(a.set)
    except ValueError as e:
        ap.error(str(e))
    from kamanbare_evaluation import offline
    bad = [s for s in a.scenarios if s not in offline.SCENARIOS]
    if bad:
        ap.error(f'unknown scenario(s) {bad}; known: {sorted(offline.SCENARIOS)}')
    if not a.duration > 0.5:
        ap.error('--duration must be more than 0.5 s')
    cases = [dict(scenario=s, speed=v, turn=w, seed=k, missing=m, duration=a.duration, controller=settings or None)
             for s in a.scenarios for v in a.speeds for w in a.turns for m in a.missing for k in a.seeds]
    with ProcessPoolExecutor(max(1, a.jobs)) as ex:
        rows = list(ex.map(one, cases))
    print(table(rows))
    if a.json:
        with open(a.json, 'w') as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
