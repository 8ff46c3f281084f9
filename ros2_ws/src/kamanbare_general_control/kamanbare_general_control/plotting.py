"""Figures of CPG runs (matplotlib, Agg backend: no screen needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .network import LEGS  # noqa: E402

COLORS = {'LEG1': 'tab:blue', 'LEG2': 'tab:orange', 'LEG3': 'tab:green', 'LEG4': 'tab:red'}


def plot_cpg(t, H, U, V, path, title='', transient=None):
    """H_k against time (like the paper's Fig. 20/22) beside the u-v phase plot (Fig. 21/23)."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.5), gridspec_kw={'width_ratios': [2.2, 1]})
    for k in (0, 3, 1, 2):  # legend in the walk's order LEG1, LEG4, LEG2, LEG3 as in the paper
        ax1.plot(t, H[:, k], color=COLORS[LEGS[k]], lw=1.2, label=f'H{k + 1} ({LEGS[k]})')
    if transient is not None and np.isfinite(transient) and transient > 0:
        ax1.axvline(transient, color='k', ls=':', lw=1)
        ax1.text(transient, ax1.get_ylim()[1] * 0.92, f' transient {transient:.2f} s', fontsize=8)
    ax1.set_xlabel('time [s]')
    ax1.set_ylabel('oscillator output H = y_flexor - y_extensor')
    ax1.set_title(f'CPG outputs {title}')
    ax1.grid(alpha=0.3)
    ax1.legend(loc='upper right', fontsize=8, ncol=2)
    for k in range(4):
        ax2.plot(U[:, 2 * k], V[:, 2 * k], color=COLORS[LEGS[k]], lw=0.8, label=f'u{2 * k + 1}, v{2 * k + 1}')
    ax2.set_xlabel('membrane potential u (flexor neurons)')
    ax2.set_ylabel('adaptation v')
    ax2.set_title('u-v phase plot')
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
