"""The batch integrator of kamanbare_tuning computes what the single-network integrator computes."""

import numpy as np
import pytest

from kamanbare_general_control.matsuoka import MatsuokaNetwork
from kamanbare_general_control.network import PRESETS, CpgConfig, outputs, paper_like_state, paper_weights
from kamanbare_tuning.batch import BatchCpg


def random_configs(rng, m):
    out = []
    for _ in range(m):
        tr = rng.uniform(0.05, 0.5)
        ta = rng.uniform(0.3, 1.5)
        b = rng.uniform(1.5, 6.0)
        a = rng.uniform(1.0 + tr / ta, 1.0 + b)
        out.append(CpgConfig(tr, ta, b, rng.uniform(0.3, 2.0), a, rng.uniform(0.0, 2.0)))
    return out


@pytest.mark.parametrize('gait', ['walk', 'trot', 'bound'])
@pytest.mark.parametrize('method', ['rk4', 'euler'])
def test_batch_equals_one_network_at_a_time(gait, method):
    rng = np.random.default_rng(7)
    configs = random_configs(rng, 5) + [PRESETS['paper-tuned'], PRESETS['paper-initial']]
    u0 = rng.uniform(0.0, 1.0, (len(configs), 8))
    v0 = rng.uniform(0.0, 0.5, (len(configs), 8))
    batch = BatchCpg(configs, gait, method)
    batch.set_state(u0, v0)
    t, h = batch.simulate(2.0, 1e-3, record_every=10)
    assert h.shape == (len(configs), len(t), 4)
    for i, cfg in enumerate(configs):
        net = MatsuokaNetwork(paper_weights(cfg.a, cfg.c, gait), cfg.params, method)
        net.set_state(u0[i], v0[i])
        t1, U, _V = net.simulate(2.0, 1e-3, record_every=10)
        np.testing.assert_allclose(t, t1)
        np.testing.assert_allclose(h[i], outputs(U), rtol=0, atol=1e-10)
        np.testing.assert_allclose(batch.u[i], net.u, rtol=0, atol=1e-10)


def test_batch_from_a_shared_start_and_feed():
    cfg = PRESETS['paper-tuned']
    batch = BatchCpg([cfg, cfg.with_(c=0.5)])
    batch.set_state(*paper_like_state())
    feed = np.linspace(-0.2, 0.2, 8)
    batch.set_feed(feed)
    _t, h = batch.simulate(1.0, 1e-3)
    for i, c in enumerate(batch.configs()):
        net = MatsuokaNetwork(paper_weights(c.a, c.c), c.params)
        net.set_state(*paper_like_state())
        net.set_feed(feed)
        _t1, U, _V = net.simulate(1.0, 1e-3)
        np.testing.assert_allclose(h[i], outputs(U), atol=1e-10)
    assert np.ptp(h[0, :, 0] - h[1, :, 0]) > 1e-3    # the two parameter sets really differ


@pytest.mark.parametrize('params, match', [
    (np.zeros((0, 6)), r'\(M, 6\)'),
    (np.ones((2, 5)), r'\(M, 6\)'),
    ([[0.0, 0.5, 2, 1, 2, 1]], 'Tr and Ta'),
    ([[0.1, 0.5, -2, 1, 2, 1]], '>= 0'),
    ([[0.1, 0.5, np.nan, 1, 2, 1]], 'finite'),
])
def test_bad_parameters_are_refused(params, match):
    with pytest.raises(ValueError, match=match):
        BatchCpg(params)


def test_bad_steps_are_refused():
    b = BatchCpg([PRESETS['paper-tuned']])
    with pytest.raises(ValueError, match='dt'):
        b.step(0.0)
    with pytest.raises(ValueError, match='duration'):
        b.simulate(-1.0, 1e-3)
    with pytest.raises(ValueError, match='method'):
        BatchCpg([PRESETS['paper-tuned']], method='rk45')
