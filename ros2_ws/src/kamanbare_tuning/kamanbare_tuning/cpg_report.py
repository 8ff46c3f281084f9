"""The CPG tuner's report: the result against the targets and the paper's two hand-tuned sets
(a markdown table), the outputs of the tuned and the paper's set (a figure), the parameter file."""

from __future__ import annotations

import math

import numpy as np

from kamanbare_general_control.network import LEGS, PRESETS, CpgConfig

from .cpg import CpgTarget, Measured, circ_dist, inside, measure


def _f(x, digits=4):
    return '–' if x is None or (isinstance(x, float) and math.isnan(x)) else f'{x:.{digits}g}'


def compare(result_cfg: CpgConfig, target: CpgTarget, duration: float, dt: float = 1e-3, init=None):
    """[(name, CpgConfig, Measured)] for the tuned set and the paper's two sets, one batch, one start."""
    rows = [('tuned', result_cfg), ('paper-tuned (6.3)', PRESETS['paper-tuned']),
            ('paper-initial (6.2)', PRESETS['paper-initial'])]
    ms, trace = measure([c for _n, c in rows], target, duration, dt, init, record_every=1)
    return [(n, c, m) for (n, c), m in zip(rows, ms)], trace


def table(rows, target: CpgTarget) -> str:
    lags = ', '.join(f'{x:g}' for x in target.lags)
    out = ['| set | Tr [s] | Ta [s] | b | u0 | a | c | 1+Tr/Ta < a < 1+b | period [s] | amplitude | '
           'phase lags (LEG1..4) | max lag error | transient [s] |',
           '|---|---|---|---|---|---|---|---|---|---|---|---|---|',
           f'| target | | | | | | | yes | {target.period:.4g} | {target.amplitude:.4g} | {lags} | 0 | '
           + ('as short as possible' if target.transient is None else f'≤ {target.transient:g}') + ' |']
    for name, c, m in rows:
        amp = float(np.mean(m.amplitude)) if m.oscillating else math.nan
        lag_txt = ', '.join(f'{x:.3f}' for x in m.lags) if m.oscillating else '–'
        err = float(np.max(circ_dist(m.lags, target.lags))) if m.oscillating else math.nan
        tr = _f(m.transient, 3) if m.settled else ('not settled' if m.oscillating else '–')
        out.append(f'| {name} | {c.tr:.4g} | {c.ta:.4g} | {c.b:.4g} | {c.u0:.4g} | {c.a:.4g} | {c.c:.4g} | '
                   f'{"yes" if inside(c) else "no"} | {_f(m.period)} | {_f(amp)} | {lag_txt} | {_f(err, 2)} | {tr} |')
    return '\n'.join(out)


def plot(rows, trace, path: str, title: str = '') -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t, h = trace
    colors = ('tab:blue', 'tab:orange', 'tab:green', 'tab:red')
    shown = rows[:2]
    fig, axes = plt.subplots(len(shown), 1, figsize=(11, 2.8 * len(shown)), sharex=True)
    for i, (ax, (name, c, m)) in enumerate(zip(np.atleast_1d(axes), shown)):
        for k in (0, 3, 1, 2):
            ax.plot(t, h[i, :, k], color=colors[k], lw=1.0, label=f'H{k + 1} ({LEGS[k]})')
        if m.settled:
            ax.axvline(m.transient, color='k', ls='--', lw=1)
            ax.text(m.transient, ax.get_ylim()[1] * 0.85, f'  settled {m.transient:.2f} s', fontsize=9)
        ax.set_title(f'{name}: Tr {c.tr:.3g}, Ta {c.ta:.3g}, b {c.b:.3g}, u0 {c.u0:.3g}, a {c.a:.3g}, c {c.c:.3g}'
                     f' - period {_f(m.period)} s, amplitude {_f(float(np.mean(m.amplitude)))}', fontsize=10)
        ax.set_ylabel('H_k')
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(loc='upper right', ncol=4, fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel('time [s] (both from the paper-like start state)')
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def params_yaml(cfg: CpgConfig, target: CpgTarget, m: Measured, command: str) -> str:
    """A ROS 2 parameter file for general_control (its parameter names) with the tuned CPG."""
    return (f'# Matsuoka CPG parameters found by: {command}\n'
            f'# measured from the paper-like start: period {m.period:.4f} s, amplitude '
            f'{float(np.mean(m.amplitude)):.4f}, phase lags {", ".join(f"{x:.3f}" for x in m.lags)}, '
            f'transient {m.transient:.3f} s\n'
            '/**:\n  ros__parameters:\n'
            f'    tr: {cfg.tr:.6g}\n    ta: {cfg.ta:.6g}\n    b: {cfg.b:.6g}\n    u0: {cfg.u0:.6g}\n'
            f'    w_intra: {-cfg.a:.6g}\n    w_inter: {-cfg.c:.6g}\n    gait: {target.gait}\n')
