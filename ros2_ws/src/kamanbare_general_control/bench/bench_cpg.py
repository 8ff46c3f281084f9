"""Microseconds per CPG network step (8 neurons), RK4 and Euler, against baselines in the same run.

Baselines: the same RK4 written neuron by neuron in plain Python, and scipy's solve_ivp (RK45,
adaptive, rtol 1e-6) over the same span, reported per 1 ms of simulated time. Also the cost per
network when 1000 networks are integrated as one batch (parameter sweeps, optimisation).
Prints 'BENCH {json}' rows for scripts/bench.
"""

import json
import time

import numpy as np
from scipy.integrate import solve_ivp

from kamanbare_general_control.matsuoka import MatsuokaNetwork
from kamanbare_general_control.network import PRESETS, paper_like_state, paper_weights

CFG = PRESETS['paper-tuned']
W = paper_weights(CFG.a, CFG.c)
DT = 1e-3
SPAN = 5.0
STEPS = int(SPAN / DT)


def best_of(fn, repeat=3):
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run_network(method):
    net = MatsuokaNetwork(W, CFG.params, method)
    net.set_state(*paper_like_state())
    for _ in range(STEPS):
        net.step(DT)
    return net


def python_loop_rk4():
    p = CFG.params
    w = W.tolist()
    n = 8
    u = list(paper_like_state()[0])
    v = [0.0] * n

    def rhs(u, v):
        y = [x if x > 0.0 else 0.0 for x in u]
        du = [0.0] * n
        dv = [0.0] * n
        for i in range(n):
            s = 0.0
            wi = w[i]
            for j in range(n):
                s += wi[j] * y[j]
            du[i] = (s + p.u0 - p.b * v[i] - u[i]) / p.tr
            dv[i] = (y[i] - v[i]) / p.ta
        return du, dv

    h = DT
    for _ in range(STEPS):
        k1u, k1v = rhs(u, v)
        k2u, k2v = rhs([a + 0.5 * h * b for a, b in zip(u, k1u)], [a + 0.5 * h * b for a, b in zip(v, k1v)])
        k3u, k3v = rhs([a + 0.5 * h * b for a, b in zip(u, k2u)], [a + 0.5 * h * b for a, b in zip(v, k2v)])
        k4u, k4v = rhs([a + h * b for a, b in zip(u, k3u)], [a + h * b for a, b in zip(v, k3v)])
        u = [a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(u, k1u, k2u, k3u, k4u)]
        v = [a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(v, k1v, k2v, k3v, k4v)]
    return u


def scipy_run():
    net = MatsuokaNetwork(W, CFG.params)

    def f(t, x):
        du, dv = net.derivatives(x[:8], x[8:])
        return np.concatenate([du, dv])

    u, v = paper_like_state()
    return solve_ivp(f, (0.0, SPAN), np.concatenate([u, v]), method='RK45', rtol=1e-6, atol=1e-9)


def batch_run(m=1000, steps=500):
    net = MatsuokaNetwork(W, CFG.params)
    rng = np.random.default_rng(0)
    net.set_state(rng.uniform(0, 1, (m, 8)), rng.uniform(0, 0.5, (m, 8)))
    for _ in range(steps):
        net.step(DT)


def row(**kw):
    print('BENCH ' + json.dumps(kw), flush=True)


def main():
    us = lambda seconds: seconds / STEPS * 1e6  # noqa: E731
    rk4 = us(best_of(lambda: run_network('rk4')))
    euler = us(best_of(lambda: run_network('euler')))
    loop = us(best_of(python_loop_rk4, repeat=2))
    sp = us(best_of(scipy_run, repeat=2))
    batch = best_of(batch_run, repeat=2) / 500 / 1000 * 1e6
    # agreement check: the vectorised RK4 and the plain loop compute the same trajectory
    diff = float(np.max(np.abs(np.array(python_loop_rk4()) - run_network('rk4').u)))
    print(f'vectorised RK4 vs per-neuron loop, max |u| difference after {SPAN:g} s: {diff:.2e}')
    row(figure='CPG step, RK4 (8 neurons)', value=round(rk4, 2), unit='us/step', baseline=round(loop, 2),
        baseline_name='per-neuron Python RK4', ratio=round(loop / rk4, 2), target='faster than baseline',
        met=rk4 < loop)
    row(figure='CPG step, Euler (8 neurons)', value=round(euler, 2), unit='us/step', baseline=round(loop, 2),
        baseline_name='per-neuron Python RK4', ratio=round(loop / euler, 2), target='faster than baseline',
        met=euler < loop)
    # solve_ivp takes adaptive steps much longer than 1 ms where the dynamics allow: it is the
    # offline-accuracy baseline, not a fixed-rate controller
    row(figure='CPG 1 ms of sim time, RK4', value=round(rk4, 2), unit='us', baseline=round(sp, 2),
        baseline_name='scipy solve_ivp RK45', ratio=round(sp / rk4, 2), target='faster than baseline',
        met=rk4 < sp)
    row(figure='CPG step per network, batch of 1000', value=round(batch, 3), unit='us/step', baseline=round(rk4, 2),
        baseline_name='single network RK4', ratio=round(rk4 / batch, 1), target='>= 10x', met=rk4 / batch >= 10)
    row(figure='real-time factor of one CPG at 1 ms steps', value=round(1000.0 / rk4, 1), unit='x', baseline=None,
        baseline_name='', ratio=None, target='>= 10x (the sim target; the CPG must not be the bottleneck)',
        met=1000.0 / rk4 >= 10)


if __name__ == '__main__':
    main()
