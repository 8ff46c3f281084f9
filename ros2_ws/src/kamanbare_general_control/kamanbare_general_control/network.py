"""The paper's four-oscillator CPG: eight Matsuoka neurons, one flexor/extensor pair per hip.

Numbering (paper section 4.2): neurons 1, 2 drive LEG1 (front left), 3, 4 LEG2 (front right),
5, 6 LEG3 (rear left), 7, 8 LEG4 (rear right). The odd neuron of each pair is the flexor, the even
one the extensor, and the oscillator output is ``H_k = y_flexor - y_extensor``. In 0-based arrays
leg k (0..3) has its flexor at index 2k and its extensor at 2k + 1.

Weights: ``-a`` between the two neurons of one oscillator, ``-c`` between same-type neurons of
different oscillators, 0 elsewhere (the paper's matrix). That all-to-all network is symmetric under
any permutation of the legs, so it does not choose the order of the legs: its stable rhythm is a
quarter-period rotating wave (a walk) in whatever order the initial state leans towards.
``start_state`` computes the state that starts a chosen pattern on its limit cycle.

Gaits with legs in phase (trot, pace, bound) are not stable in the paper's matrix (in-phase
flexors inhibit each other and the network drifts back to a walk). For those gaits the coupling
between legs that should move together is removed (weight 0), keeping the inhibition between legs
half a period apart; every weight stays <= 0.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import functools

import numpy as np

from . import theory
from .matsuoka import MatsuokaNetwork, MatsuokaParams

LEGS = ('LEG1', 'LEG2', 'LEG3', 'LEG4')
LEG_NAMES = {'LEG1': 'front left', 'LEG2': 'front right', 'LEG3': 'rear left', 'LEG4': 'rear right'}
N_NEURONS = 8

# Phase of each leg (LEG1..LEG4) in cycles, as a lag behind LEG1.
GAITS = {
    # lateral-sequence walk LEG1, LEG4, LEG2, LEG3 (FL, RR, FR, RL), a quarter period apart
    'walk': (0.0, 0.5, 0.75, 0.25),
    'trot': (0.0, 0.5, 0.5, 0.0),    # diagonal pairs together
    'pace': (0.0, 0.5, 0.0, 0.5),    # lateral pairs together
    'bound': (0.0, 0.0, 0.5, 0.5),   # front pair, then rear pair
}


@dataclass(frozen=True)
class CpgConfig:
    """Neuron parameters plus the two inhibition magnitudes of the paper's weight matrix."""

    tr: float
    ta: float
    b: float
    u0: float
    a: float  # inhibition between the flexor and extensor of one oscillator (weight -a)
    c: float  # inhibition between same-type neurons of different oscillators (weight -c)

    @property
    def params(self) -> MatsuokaParams:
        return MatsuokaParams(self.tr, self.ta, self.b, self.u0)

    def validate(self) -> None:
        self.params.validate()
        if not (np.isfinite(self.a) and self.a >= 0.0):
            raise ValueError(f'a must be >= 0 (weight -a <= 0), got {self.a}')
        if not (np.isfinite(self.c) and self.c >= 0.0):
            raise ValueError(f'c must be >= 0 (weight -c <= 0), got {self.c}')

    def with_(self, **changes) -> 'CpgConfig':
        return replace(self, **changes)


PRESETS = {
    'paper-initial': CpgConfig(tr=0.05, ta=0.5, b=2.0, u0=1.0, a=2.0, c=1.0),   # section 6.2
    'paper-tuned': CpgConfig(tr=0.4, ta=0.5, b=4.0, u0=1.0, a=1.8, c=1.2),     # section 6.3
}


def gait_phases(gait: str) -> tuple[float, ...]:
    try:
        return GAITS[gait]
    except KeyError:
        raise ValueError(f'unknown gait {gait!r}; choose one of {sorted(GAITS)}') from None


def paper_weights(a: float, c: float, gait: str = 'walk') -> np.ndarray:
    """The 8 x 8 weight matrix; for gaits with in-phase legs their mutual coupling is 0."""
    phases = gait_phases(gait)
    w = np.zeros((N_NEURONS, N_NEURONS))
    for i in range(N_NEURONS):
        for j in range(N_NEURONS):
            li, lj = i // 2, j // 2
            if i == j:
                continue
            if li == lj:
                w[i, j] = -a
            elif i % 2 == j % 2:
                in_phase = abs((phases[li] - phases[lj]) % 1.0) < 1e-9
                w[i, j] = 0.0 if (in_phase and gait != 'walk') else -c
    return w


def outputs(u: np.ndarray) -> np.ndarray:
    """H_k = y_flexor - y_extensor for each leg; works on (..., 8) arrays."""
    y = np.maximum(u, 0.0)
    return y[..., 0::2] - y[..., 1::2]


PAPER_LIKE_U = (0.1, 0.0, 0.05, 0.0, 0.025, 0.0, 0.075, 0.0)


def paper_like_state():
    """An initial state of the kind the paper's integrator blocks start from: constants, not a
    point on the cycle. Every neuron at rest except the flexors, which get small staggered
    potentials (LEG1 0.1, LEG4 0.075, LEG2 0.05, LEG3 0.025); v = 0. From it the network settles
    into a walk whose leg order the dynamics choose (LEG1, LEG4, LEG3, LEG2 with both presets),
    which is the paper's observation that the initial conditions decide the gait.
    """
    return np.array(PAPER_LIKE_U), np.zeros(N_NEURONS)


def _upward_crossings(t, h):
    idx = np.nonzero((h[:-1] < 0.0) & (h[1:] >= 0.0))[0]
    frac = -h[idx] / (h[idx + 1] - h[idx])
    return t[idx] + frac * (t[idx + 1] - t[idx]), idx


@functools.lru_cache(maxsize=64)
def _start_state_cached(config: CpgConfig, gait: str, dt: float, method: str):
    phases = gait_phases(gait)
    net = MatsuokaNetwork(paper_weights(config.a, config.c, gait), config.params, method)
    net.set_state(*paper_like_state())
    # let the network find its limit cycle from a paper-like start, then copy LEG1's recorded
    # trajectory into every leg with the gait's lag; repeat so the copy is self-consistent.
    guess = theory.period(config.tr, config.ta, config.b, config.a)
    if not guess > 0.0:
        guess = 4.0 * (config.tr + config.ta)
    net.simulate(8.0 * guess, dt)
    for _ in range(3):
        t, U, V = net.simulate(5.0 * guess, dt)
        h = outputs(U)[:, 0]
        tc, idx = _upward_crossings(t, h)
        if len(tc) < 2 or np.ptp(h[len(h) // 2:]) < 1e-6:
            raise RuntimeError(f'the network does not oscillate with {config} ({gait})')
        period = float(tc[-1] - tc[-2])
        now = idx[-1] + 1
        u = np.empty(N_NEURONS)
        v = np.empty(N_NEURONS)
        for k, ph in enumerate(phases):
            j = now - int(round(ph * period / dt))
            u[2 * k:2 * k + 2] = U[j, 0:2]
            v[2 * k:2 * k + 2] = V[j, 0:2]
        net.set_state(u, v)
    return tuple(net.u), tuple(net.v), period


def start_state(config: CpgConfig, gait: str = 'walk', dt: float = 1e-3, method: str = 'rk4'):
    """State (u, v) on the network's limit cycle for ``gait``, LEG1 at its upward zero crossing.

    Raises RuntimeError when the network cannot oscillate with these parameters.
    """
    config.validate()
    u, v, _ = _start_state_cached(config, gait, float(dt), method)
    return np.array(u), np.array(v)


def cycle_period(config: CpgConfig, gait: str = 'walk', dt: float = 1e-3, method: str = 'rk4') -> float:
    """The network's measured limit-cycle period [s] for ``gait`` (RuntimeError if it cannot oscillate)."""
    config.validate()
    return _start_state_cached(config, gait, float(dt), method)[2]


class QuadrupedCpg:
    """The paper's network with a gait, ready to step: ``cpg.step(dt); cpg.h``."""

    def __init__(self, config: CpgConfig, gait: str = 'walk', method: str = 'rk4',
                 init: str = 'phase', seed: int = 0):
        config.validate()
        self.config = config
        self.gait = gait
        self.method = method
        self.net = MatsuokaNetwork(paper_weights(config.a, config.c, gait), config.params, method)
        self.reset(init, seed)

    def reset(self, init: str = 'phase', seed: int = 0) -> None:
        """Start over: 'phase' = on the gait's limit cycle, 'paper' = paper-like constants,
        'random' = uniform random u in [0, 1), v in [0, 0.5) from ``seed``."""
        if init == 'phase':
            self.net.set_state(*start_state(self.config, self.gait, method=self.method))
        elif init == 'paper':
            self.net.set_state(*paper_like_state())
        elif init == 'random':
            rng = np.random.default_rng(seed)
            self.net.set_state(rng.uniform(0.0, 1.0, N_NEURONS), rng.uniform(0.0, 0.5, N_NEURONS))
        else:
            raise ValueError(f"init must be 'phase', 'paper' or 'random', got {init!r}")

    def set_config(self, config: CpgConfig) -> None:
        """Change parameters live; the state is kept, so outputs stay continuous."""
        config.validate()
        self.net.set_params(config.params)
        self.net.set_weights(paper_weights(config.a, config.c, self.gait))
        self.config = config

    def set_gait(self, gait: str) -> None:
        """Switch the coupling to another gait; the state is kept (the network re-locks)."""
        gait_phases(gait)
        self.gait = gait
        self.net.set_weights(paper_weights(self.config.a, self.config.c, gait))

    def set_feed(self, feed) -> None:
        self.net.set_feed(feed)

    def step(self, dt: float) -> None:
        self.net.step(dt)

    @property
    def h(self) -> np.ndarray:
        return outputs(self.net.u)

    @property
    def u(self) -> np.ndarray:
        return self.net.u

    @property
    def v(self) -> np.ndarray:
        return self.net.v
