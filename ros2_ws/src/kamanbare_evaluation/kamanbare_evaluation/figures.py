"""Regenerate the README's locomotion and climbing figures from offline closed-loop runs.

    python -m kamanbare_evaluation.figures --out docs/figures [--seeds 5] [--duration 20]

Writes gait diagrams (per leg, stance bars over time like the paper's Fig. 12, from the sim's foot
contacts on the ground and claw grips on bark), and ``climbing.json`` / ``climbing.md`` with the
climbing speed per scenario and the success rate over seeds with and without feedback on a wall
whose bark has missing patches. Every figure is measured by the run that writes it.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kamanbare_description.model import BODY  # noqa: E402

from . import offline  # noqa: E402

BODY_LENGTH = BODY.x  # m, the body box of the URDF
ORDER = (0, 3, 1, 2)  # LEG1, LEG4, LEG2, LEG3: the paper's legend order


def gait_diagram(run: offline.Run, path, title: str, window=(5.0, 15.0)):
    fig, ax = plt.subplots(figsize=(10, 2.8))
    m = (run.t >= window[0]) & (run.t <= window[1])
    t = run.t[m]
    for row, k in enumerate(ORDER):
        on = run.contact[m, k]
        edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
        for a, b in zip(edges[0::2], edges[1::2]):
            ax.broken_barh([(t[a], t[min(b, len(t) - 1)] - t[a])], (row - 0.35, 0.7), color='0.25')
    ax.set_yticks(range(4))
    ax.set_yticklabels([f'LEG{k + 1}' for k in ORDER])
    ax.invert_yaxis()
    ax.set_xlabel('sim time [s]')
    duty = run.contact[m].mean(axis=0)
    ax.set_title(f'{title}: stance (dark) per leg; duty factor ' + ', '.join(
        f'LEG{k + 1} {duty[k]:.2f}' for k in ORDER), fontsize=9)
    ax.set_xlim(*window)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return duty


def step_responses(path, amp=0.3, duration=0.6):
    """0.3 rad steps of j11, j12, j13 on the sim's motor model with the tuned boards (flat ground)."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    figures = {}
    for joint in ('j11', 'j12', 'j13'):
        tt, y, f = offline.step_response(joint, amp, duration, tail=20)
        figures[joint] = {k: round(v, 4) for k, v in f.items()}
        ax.plot(tt * 1000, y * amp, label=f'{joint}: rise {f["rise_time_s"] * 1000:.0f} ms, overshoot '
                f'{f["overshoot"] * 100:.1f} %')
    ax.axhline(amp, color='k', ls=':', lw=1)
    ax.set_xlabel('time after the step [ms]')
    ax.set_ylabel('joint angle change [rad]')
    ax.set_title('0.3 rad step, tuned PID on the sim motor model')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return figures


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--out', type=pathlib.Path, default=pathlib.Path('docs/figures'))
    ap.add_argument('--seeds', type=int, default=5)
    ap.add_argument('--duration', type=float, default=20.0)
    ap.add_argument('--missing', type=float, default=0.2, help='fraction of bark patches that cannot be gripped')
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {'duration_s': args.duration, 'scenarios': {}, 'missing_support': {},
              'step_response': step_responses(args.out / 'step-response.png')}
    print('step response', result['step_response'], flush=True)
    for name, speed in (('walk', 0.05), ('wall', 0.05), ('trunk', 0.05), ('slope', 0.05)):
        r = offline.run(name, duration=args.duration, speed=speed)
        axis = 0 if name == 'walk' else 2
        dist = r.climbed(axis) if name != 'slope' else float(np.hypot(r.climbed(0), r.climbed(2)))
        moving = args.duration - 0.5
        duty = gait_diagram(r, args.out / f'gait-{name}.png', f'{name}, 0.05 m/s commanded')
        result['scenarios'][name] = {
            'distance_m': round(dist, 4), 'speed_m_s': round(dist / moving, 4),
            'body_lengths_per_s': round(dist / moving / BODY_LENGTH, 4), 'fell': r.fell,
            'duty_factor': [round(float(d), 3) for d in duty], 'wall_time_s': round(r.wall_time, 1),
            'touchdowns_without_grip': int(r.status['no_support_events'])}
        print(name, result['scenarios'][name], flush=True)
    for feedback in (True, False):
        rows = []
        for seed in range(args.seeds):
            r = offline.run('wall', duration=args.duration, missing=args.missing, seed=seed, feedback=feedback)
            rows.append({'seed': seed, 'climbed_m': round(r.climbed(), 4), 'fell': r.fell,
                         'stopped': bool(r.status['support_report']), 'report': r.status['support_report']})
            print('feedback' if feedback else 'open loop', rows[-1], flush=True)
        climbed = [x['climbed_m'] for x in rows]
        result['missing_support']['closed_loop' if feedback else 'open_loop'] = {
            'runs': rows, 'never_fell': sum(not x['fell'] for x in rows), 'reached_end': sum(
                not x['fell'] and not x['stopped'] for x in rows), 'mean_climb_m': round(float(np.mean(climbed)), 4)}
    r = offline.run('wall', duration=args.duration, feedback=False)
    result['intact_bark_open_loop'] = {'climbed_m': round(r.climbed(), 4), 'fell': r.fell}
    print('open loop on intact bark', result['intact_bark_open_loop'], flush=True)
    (args.out / 'climbing.json').write_text(json.dumps(result, indent=2))
    print(f'wrote {args.out}/climbing.json and gait-*.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
