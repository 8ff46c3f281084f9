"""Matsuoka neural oscillator networks (ROS-free).

For neuron i of N (the paper's equations 1 to 3)::

    Tr * du_i/dt + u_i = sum_j w_ij * y_j + u0 - b * v_i + feed_i
    Ta * dv_i/dt + v_i = y_i
    y_i = max(0, u_i)

``MatsuokaNetwork`` integrates any weight matrix with a fixed step, by classical RK4 (default) or
explicit Euler. The state may also be a batch: ``u`` and ``v`` of shape ``(M, N)`` integrate M
independent networks with the same weights at once (parameter sweeps, optimisation).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

METHODS = ('rk4', 'euler')


@dataclass(frozen=True)
class MatsuokaParams:
    """The neuron parameters shared by every neuron of a network."""

    tr: float  # rise time constant Tr [s]
    ta: float  # adaptation time constant Ta [s]
    b: float   # adaptation constant
    u0: float  # tonic drive

    def validate(self) -> None:
        for name in ('tr', 'ta', 'b', 'u0'):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f'{name} must be finite, got {value!r}')
        if self.tr <= 0.0:
            raise ValueError(f'Tr must be > 0 s, got {self.tr}')
        if self.ta <= 0.0:
            raise ValueError(f'Ta must be > 0 s, got {self.ta}')
        if self.b < 0.0:
            raise ValueError(f'b must be >= 0, got {self.b}')
        if self.u0 < 0.0:
            raise ValueError(f'u0 must be >= 0, got {self.u0}')


def validate_weights(weights: np.ndarray) -> np.ndarray:
    """Return ``weights`` as a float N x N array, or raise ValueError saying what is wrong."""
    w = np.array(weights, dtype=float)
    if w.ndim != 2 or w.shape[0] != w.shape[1] or w.shape[0] == 0:
        raise ValueError(f'weight matrix must be square N x N, got shape {w.shape}')
    if not np.all(np.isfinite(w)):
        raise ValueError('weight matrix must be finite')
    if np.any(np.diag(w) != 0.0):
        raise ValueError('weight matrix must have w_ii = 0 (no self-connection)')
    return w


class MatsuokaNetwork:
    """A network of N Matsuoka neurons integrated with a fixed time step.

    Internally the state is one vector x = [u, v] and the right-hand side is affine in
    z = [u, v, y]: dx/dt = z @ M.T + k, so one RK4 stage costs one max, one concatenate and one
    small matrix product, for one network or a batch of them alike.
    """

    def __init__(self, weights, params: MatsuokaParams, method: str = 'rk4'):
        params.validate()
        if method not in METHODS:
            raise ValueError(f'method must be one of {METHODS}, got {method!r}')
        self.weights = validate_weights(weights)
        self.n = self.weights.shape[0]
        self.method = method
        self.params = params
        self._x = np.zeros(2 * self.n)
        self._feed = np.zeros(self.n)
        self._rebuild()

    def _rebuild(self) -> None:
        n, p = self.n, self.params
        m = np.zeros((2 * n, 3 * n))
        eye = np.eye(n)
        m[:n, :n] = -eye / p.tr            # -u / Tr
        m[:n, n:2 * n] = -p.b * eye / p.tr  # -b v / Tr
        m[:n, 2 * n:] = self.weights / p.tr  # W y / Tr
        m[n:, n:2 * n] = -eye / p.ta        # -v / Ta
        m[n:, 2 * n:] = eye / p.ta          # y / Ta
        self._m_t = m.T.copy()
        k = np.zeros(self._feed.shape[:-1] + (2 * n,))
        k[..., :n] = (p.u0 + self._feed) / p.tr
        self._k = k

    # -- state ------------------------------------------------------------------------------
    @property
    def u(self) -> np.ndarray:
        return self._x[..., :self.n]

    @property
    def v(self) -> np.ndarray:
        return self._x[..., self.n:]

    @property
    def y(self) -> np.ndarray:
        return np.maximum(self.u, 0.0)

    @property
    def feed(self) -> np.ndarray:
        return self._feed

    def set_state(self, u, v) -> None:
        u = np.array(u, dtype=float)
        v = np.array(v, dtype=float)
        if u.shape[-1] != self.n or v.shape != u.shape:
            raise ValueError(f'state must have {self.n} neurons per network, got {u.shape} / {v.shape}')
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v))):
            raise ValueError('state must be finite')
        self._x = np.concatenate([u, v], axis=-1)

    def set_feed(self, feed) -> None:
        f = np.array(feed, dtype=float)
        if f.shape[-1] != self.n or not np.all(np.isfinite(f)):
            raise ValueError(f'feed must be {self.n} finite values per network, got {f.shape}')
        self._feed = f
        self._rebuild()

    def set_params(self, params: MatsuokaParams) -> None:
        """Change Tr, Ta, b, u0 in place: the state is kept, so the output does not jump."""
        params.validate()
        self.params = params
        self._rebuild()

    def set_weights(self, weights) -> None:
        w = validate_weights(weights)
        if w.shape != self.weights.shape:
            raise ValueError(f'weight matrix must stay {self.weights.shape}, got {w.shape}')
        self.weights = w
        self._rebuild()

    # -- dynamics ---------------------------------------------------------------------------
    def _rhs(self, x: np.ndarray) -> np.ndarray:
        n = self.n
        z = np.concatenate([x, np.maximum(x[..., :n], 0.0)], axis=-1)
        return z @ self._m_t + self._k

    def derivatives(self, u, v):
        """Return (du/dt, dv/dt) at state (u, v) with the current feed."""
        d = self._rhs(np.concatenate([np.asarray(u, float), np.asarray(v, float)], axis=-1))
        return d[..., :self.n], d[..., self.n:]

    def step(self, dt: float) -> None:
        """Advance the state by one step of dt seconds."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt must be a positive finite number of seconds, got {dt!r}')
        x = self._x
        if self.method == 'euler':
            self._x = x + dt * self._rhs(x)
            return
        f = self._rhs
        k1 = f(x)
        k2 = f(x + (0.5 * dt) * k1)
        k3 = f(x + (0.5 * dt) * k2)
        k4 = f(x + dt * k3)
        self._x = x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)

    def simulate(self, duration: float, dt: float, record_every: int = 1):
        """Integrate for ``duration`` seconds; return (t, U, V) sampled every ``record_every`` steps.

        t has shape (K,), U and V shape (K,) + state shape; the first sample is the initial state.
        """
        if not (duration > 0.0 and math.isfinite(duration)):
            raise ValueError(f'duration must be > 0 s, got {duration!r}')
        if not (dt > 0.0 and math.isfinite(dt)) or dt > duration:
            raise ValueError(f'dt must be in (0, duration], got {dt!r}')
        if record_every < 1:
            raise ValueError('record_every must be >= 1')
        steps = int(round(duration / dt))
        k = steps // record_every + 1
        U = np.empty((k,) + self.u.shape)
        V = np.empty((k,) + self.v.shape)
        U[0], V[0] = self.u, self.v
        j = 1
        for i in range(1, steps + 1):
            self.step(dt)
            if i % record_every == 0:
                U[j], V[j] = self.u, self.v
                j += 1
        t = np.arange(k) * dt * record_every
        return t, U, V
