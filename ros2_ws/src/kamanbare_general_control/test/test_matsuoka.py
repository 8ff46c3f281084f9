"""The Matsuoka equations and integrators, against a plain per-neuron reference."""

import numpy as np
import pytest

from kamanbare_general_control.matsuoka import MatsuokaNetwork, MatsuokaParams
from kamanbare_general_control.network import paper_weights

P = MatsuokaParams(tr=0.4, ta=0.5, b=4.0, u0=1.0)


def reference_rhs(u, v, w, p, feed):
    """Equations (1)-(3) written neuron by neuron."""
    n = len(u)
    y = [max(0.0, x) for x in u]
    du, dv = [], []
    for i in range(n):
        s = sum(w[i][j] * y[j] for j in range(n))
        du.append((s + p.u0 - p.b * v[i] + feed[i] - u[i]) / p.tr)
        dv.append((y[i] - v[i]) / p.ta)
    return np.array(du), np.array(dv)


def test_derivatives_match_the_equations():
    rng = np.random.default_rng(3)
    w = -rng.uniform(0, 2, (8, 8))
    np.fill_diagonal(w, 0.0)
    net = MatsuokaNetwork(w, P)
    feed = rng.normal(0, 0.3, 8)
    net.set_feed(feed)
    for _ in range(5):
        u, v = rng.normal(0, 1, 8), rng.uniform(0, 1, 8)
        du, dv = net.derivatives(u, v)
        rdu, rdv = reference_rhs(u, v, w, P, feed)
        np.testing.assert_allclose(du, rdu, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dv, rdv, rtol=1e-12, atol=1e-12)


def _final(method, dt, duration=2.0, u=(0.1, 0, 0.05, 0, 0.025, 0, 0.075, 0)):
    net = MatsuokaNetwork(paper_weights(1.8, 1.2), P, method)
    net.set_state(u, np.zeros(8))
    net.simulate(duration, dt)
    return net.u.copy()


@pytest.mark.parametrize('method, order', [('rk4', 4), ('euler', 1)])
def test_convergence_order(method, order):
    # all neurons stay active (u > 0) over this span, so the right-hand side is smooth and the
    # integrators show their textbook order; the ReLU kink limits the order across zero crossings
    u = np.full(8, 2.0)
    exact = _final('rk4', 1e-5, 0.08, u)
    e1 = np.abs(_final(method, 8e-3, 0.08, u) - exact).max()
    e2 = np.abs(_final(method, 4e-3, 0.08, u) - exact).max()
    measured = np.log2(e1 / e2)
    assert abs(measured - order) < 0.3, (e1, e2, measured)


def test_rk4_is_far_more_accurate_than_euler_over_cycles():
    exact = _final('rk4', 2.5e-4)
    assert np.abs(_final('rk4', 2e-3) - exact).max() * 100 < np.abs(_final('euler', 2e-3) - exact).max()


def test_batch_equals_single_networks():
    w = paper_weights(2.0, 1.0)
    p = MatsuokaParams(0.05, 0.5, 2.0, 1.0)
    rng = np.random.default_rng(0)
    U0, V0 = rng.uniform(0, 1, (5, 8)), rng.uniform(0, 0.5, (5, 8))
    batch = MatsuokaNetwork(w, p)
    batch.set_state(U0, V0)
    for _ in range(300):
        batch.step(1e-3)
    for k in range(5):
        one = MatsuokaNetwork(w, p)
        one.set_state(U0[k], V0[k])
        for _ in range(300):
            one.step(1e-3)
        np.testing.assert_allclose(batch.u[k], one.u, rtol=1e-12, atol=1e-12)


def test_deterministic():
    assert np.array_equal(_final('rk4', 1e-3, 1.0), _final('rk4', 1e-3, 1.0))


def test_parameter_change_keeps_state():
    net = MatsuokaNetwork(paper_weights(1.8, 1.2), P)
    net.set_state(np.full(8, 0.3), np.full(8, 0.1))
    before = net.u.copy()
    net.set_params(MatsuokaParams(0.2, 0.25, 4.0, 1.0))
    np.testing.assert_array_equal(net.u, before)


@pytest.mark.parametrize('weights, message', [
    (np.zeros((3, 4)), 'square'),
    (np.ones((2, 2)), 'w_ii = 0'),
    ([[0.0, np.nan], [0.0, 0.0]], 'finite'),
])
def test_bad_weights_are_rejected(weights, message):
    with pytest.raises(ValueError, match=message):
        MatsuokaNetwork(weights, P)


@pytest.mark.parametrize('params, message', [
    (MatsuokaParams(0.0, 0.5, 1.0, 1.0), 'Tr must be > 0'),
    (MatsuokaParams(0.1, -0.5, 1.0, 1.0), 'Ta must be > 0'),
    (MatsuokaParams(0.1, 0.5, -1.0, 1.0), 'b must be >= 0'),
    (MatsuokaParams(0.1, 0.5, 1.0, float('nan')), 'finite'),
])
def test_bad_params_are_rejected(params, message):
    with pytest.raises(ValueError, match=message):
        MatsuokaNetwork(paper_weights(1.8, 1.2), params)


def test_bad_step_and_state_rejected():
    net = MatsuokaNetwork(paper_weights(1.8, 1.2), P)
    with pytest.raises(ValueError, match='dt'):
        net.step(0.0)
    with pytest.raises(ValueError, match='8 neurons'):
        net.set_state(np.zeros(7), np.zeros(7))
    with pytest.raises(ValueError, match='method'):
        MatsuokaNetwork(paper_weights(1.8, 1.2), P, 'rk45')
