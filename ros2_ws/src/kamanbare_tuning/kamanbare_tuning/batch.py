"""Many of the paper's four-oscillator CPGs at once, each with its own parameters (vectorised numpy).

``kamanbare_general_control.matsuoka.MatsuokaNetwork`` integrates a batch of states that share one
set of parameters and one weight matrix. A parameter search needs the opposite: M networks, each
with its own Tr, Ta, b, u0, a and c. Their weight matrices are all ``-a_m * A - c_m * C`` with the
same two 0/-1 patterns (``A`` between the neurons of one oscillator, ``C`` between same-type
neurons of different oscillators, the gait's in-phase pairs left out as in
``network.paper_weights``), so the coupling of the whole batch costs two (M, 8) x (8, 8) products
per right-hand side, and the same classical RK4 (or Euler) step as the single network is applied to
every network at once. ``test_tuning_batch`` checks it against ``MatsuokaNetwork`` network by network.
"""

from __future__ import annotations

import math

import numpy as np

from kamanbare_general_control.matsuoka import METHODS
from kamanbare_general_control.network import N_NEURONS, CpgConfig, paper_weights

PARAM_NAMES = ('tr', 'ta', 'b', 'u0', 'a', 'c')


def _column(values, m: int, name: str) -> np.ndarray:
    x = np.asarray(values, dtype=float).reshape(-1)
    if x.size == 1:
        x = np.full(m, float(x[0]))
    if x.shape != (m,):
        raise ValueError(f'{name} must have one value per network ({m}), got shape {np.shape(values)}')
    if not np.all(np.isfinite(x)):
        raise ValueError(f'{name} must be finite')
    return x


class BatchCpg:
    """M independent copies of the paper's 8-neuron network, one parameter set (a row) each.

    ``params``: an (M, 6) array of Tr, Ta, b, u0, a, c, or a list of :class:`CpgConfig`.
    """

    def __init__(self, params, gait: str = 'walk', method: str = 'rk4'):
        if method not in METHODS:
            raise ValueError(f'method must be one of {METHODS}, got {method!r}')
        if len(params) and isinstance(params[0], CpgConfig):
            for cfg in params:
                cfg.validate()
            params = [[getattr(cfg, k) for k in PARAM_NAMES] for cfg in params]
        p = np.asarray(params, dtype=float)
        if p.ndim != 2 or p.shape[1] != len(PARAM_NAMES) or p.shape[0] == 0:
            raise ValueError(f'params must be an (M, 6) array of {", ".join(PARAM_NAMES)}, got shape {p.shape}')
        if not np.all(np.isfinite(p)):
            raise ValueError('params must be finite')
        tr, ta, b, u0, a, c = p.T
        if np.any(tr <= 0) or np.any(ta <= 0):
            raise ValueError('Tr and Ta must be > 0 s')
        if np.any(b < 0) or np.any(u0 < 0) or np.any(a < 0) or np.any(c < 0):
            raise ValueError('b, u0, a and c must be >= 0')
        self.m = p.shape[0]
        self.n = N_NEURONS
        self.gait = gait
        self.method = method
        self.params = p
        # the 0/-1 patterns of the two weights, so that paper_weights(a, c) = a * intra + c * inter
        self._intra_t = paper_weights(1.0, 0.0, gait).T.copy()
        self._inter_t = paper_weights(0.0, 1.0, gait).T.copy()
        self._inv_tr = (1.0 / tr)[:, None]
        self._inv_ta = (1.0 / ta)[:, None]
        self._b = b[:, None]
        self._a = a[:, None]
        self._c = c[:, None]
        self._u0 = u0[:, None]
        self.u = np.zeros((self.m, self.n))
        self.v = np.zeros((self.m, self.n))
        self.feed = np.zeros((self.m, self.n))

    def configs(self) -> list:
        return [CpgConfig(*map(float, row)) for row in self.params]

    def set_state(self, u, v) -> None:
        u = np.broadcast_to(np.asarray(u, dtype=float), (self.m, self.n)).copy()
        v = np.broadcast_to(np.asarray(v, dtype=float), (self.m, self.n)).copy()
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v))):
            raise ValueError('state must be finite')
        self.u, self.v = u, v

    def set_feed(self, feed) -> None:
        f = np.broadcast_to(np.asarray(feed, dtype=float), (self.m, self.n)).copy()
        if not np.all(np.isfinite(f)):
            raise ValueError('feed must be finite')
        self.feed = f

    def derivatives(self, u, v):
        y = np.maximum(u, 0.0)
        coupling = self._a * (y @ self._intra_t) + self._c * (y @ self._inter_t)
        du = (coupling + self._u0 + self.feed - self._b * v - u) * self._inv_tr
        dv = (y - v) * self._inv_ta
        return du, dv

    def step(self, dt: float) -> None:
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt must be a positive finite number of seconds, got {dt!r}')
        u, v = self.u, self.v
        f = self.derivatives
        if self.method == 'euler':
            du, dv = f(u, v)
            self.u, self.v = u + dt * du, v + dt * dv
            return
        h = 0.5 * dt
        k1u, k1v = f(u, v)
        k2u, k2v = f(u + h * k1u, v + h * k1v)
        k3u, k3v = f(u + h * k2u, v + h * k2v)
        k4u, k4v = f(u + dt * k3u, v + dt * k3v)
        s = dt / 6.0
        self.u = u + s * (k1u + 2.0 * (k2u + k3u) + k4u)
        self.v = v + s * (k1v + 2.0 * (k2v + k3v) + k4v)

    def simulate(self, duration: float, dt: float, record_every: int = 1):
        """Integrate every network for ``duration`` s; return (t, H) with H of shape (M, K, 4): the
        oscillator outputs y_flexor - y_extensor, sampled every ``record_every`` steps, the first
        sample the initial state. A network whose state stops being finite records NaN from then on."""
        if not (duration > 0.0 and math.isfinite(duration)):
            raise ValueError(f'duration must be > 0 s, got {duration!r}')
        if not (dt > 0.0 and math.isfinite(dt)) or dt > duration:
            raise ValueError(f'dt must be in (0, duration], got {dt!r}')
        if record_every < 1:
            raise ValueError('record_every must be >= 1')
        steps = int(round(duration / dt))
        k = steps // record_every + 1
        out = np.empty((k, self.m, 4))
        out[0] = _outputs(self.u)
        j = 1
        with np.errstate(over='ignore', invalid='ignore'):
            for i in range(1, steps + 1):
                self.step(dt)
                if i % record_every == 0:
                    out[j] = _outputs(self.u)
                    j += 1
        t = np.arange(k) * dt * record_every
        return t, np.moveaxis(out, 0, 1)


def _outputs(u: np.ndarray) -> np.ndarray:
    y = np.maximum(u, 0.0)
    return y[..., 0::2] - y[..., 1::2]
