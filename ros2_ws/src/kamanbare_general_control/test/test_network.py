"""The paper's network: weights, presets, gaits, and the figures it reproduces."""

import numpy as np
import pytest

from kamanbare_general_control import theory
from kamanbare_general_control.analysis import analyse
from kamanbare_general_control.matsuoka import MatsuokaNetwork, MatsuokaParams
from kamanbare_general_control.network import GAITS, PRESETS, QuadrupedCpg, outputs, paper_weights


def test_weight_matrix_is_the_papers():
    a, c = 1.8, 1.2
    expected = np.array([
        [0, -a, -c, 0, -c, 0, -c, 0],
        [-a, 0, 0, -c, 0, -c, 0, -c],
        [-c, 0, 0, -a, -c, 0, -c, 0],
        [0, -c, -a, 0, 0, -c, 0, -c],
        [-c, 0, -c, 0, 0, -a, -c, 0],
        [0, -c, 0, -c, -a, 0, 0, -c],
        [-c, 0, -c, 0, -c, 0, 0, -a],
        [0, -c, 0, -c, 0, -c, -a, 0],
    ])
    np.testing.assert_array_equal(paper_weights(a, c), expected)


def test_in_phase_gaits_drop_only_in_phase_coupling():
    w = paper_weights(1.8, 1.2, 'trot')  # LEG1 with LEG4, LEG2 with LEG3
    assert w[0, 6] == 0 and w[6, 0] == 0 and w[2, 4] == 0
    assert w[0, 2] == -1.2 and w[0, 4] == -1.2 and w[0, 1] == -1.8
    assert np.all(w <= 0)


def test_presets():
    assert PRESETS['paper-initial'].params == MatsuokaParams(0.05, 0.5, 2.0, 1.0)
    assert (PRESETS['paper-initial'].a, PRESETS['paper-initial'].c) == (2.0, 1.0)
    assert PRESETS['paper-tuned'].params == MatsuokaParams(0.4, 0.5, 4.0, 1.0)
    assert (PRESETS['paper-tuned'].a, PRESETS['paper-tuned'].c) == (1.8, 1.2)


def run(preset, gait='walk', init='phase', duration=25.0, **changes):
    cpg = QuadrupedCpg(PRESETS[preset].with_(**changes), gait, init=init)
    t, U, _ = cpg.net.simulate(duration, 1e-3)
    return analyse(t, outputs(U))


def assert_lags(result, gait, tol=0.01):
    for got, want in zip(result.phase_lags, GAITS[gait]):
        d = abs((got - want + 0.5) % 1.0 - 0.5)
        assert d < tol, (result.phase_lags, gait)


@pytest.mark.parametrize('preset', ['paper-initial', 'paper-tuned'])
def test_walk_starts_on_its_pattern_without_transient(preset):
    r = run(preset)
    assert r.oscillating
    assert_lags(r, 'walk')  # LEG1, LEG4, LEG2, LEG3 a quarter period apart
    assert r.transient_time == 0.0
    assert np.ptp(r.amplitude) < 0.01 * np.mean(r.amplitude)


@pytest.mark.parametrize('gait', ['trot', 'pace', 'bound'])
def test_other_gaits_with_the_tuned_set(gait):
    r = run('paper-tuned', gait)
    assert r.oscillating
    assert_lags(r, gait)
    assert r.transient_time == 0.0


def test_paper_initial_cannot_trot():
    with pytest.raises(RuntimeError, match='does not oscillate'):
        QuadrupedCpg(PRESETS['paper-initial'], 'trot')


def test_paper_like_start_has_a_transient_and_settles_into_a_walk():
    for preset in PRESETS:
        r = run(preset, init='paper', duration=30.0)
        assert r.transient_time > 1.0
        assert sorted(round(x * 4) % 4 for x in r.phase_lags) == [0, 1, 2, 3]  # a quarter-phase wave


def test_measured_figures_of_the_two_presets():
    """The figures the README quotes (and the paper compares with)."""
    init, tuned = run('paper-initial'), run('paper-tuned')
    assert init.period == pytest.approx(0.982, abs=0.005)
    assert tuned.period == pytest.approx(2.064, abs=0.01)
    assert np.mean(init.amplitude) == pytest.approx(0.570, abs=0.005)
    assert np.mean(tuned.amplitude) == pytest.approx(0.311, abs=0.005)
    # the tuned set halves the amplitude, as Fig. 22 against Fig. 20 shows (0.4 against 0.8)
    assert 0.45 < np.mean(tuned.amplitude) / np.mean(init.amplitude) < 0.65


def test_u0_scales_amplitude_and_time_constants_scale_period():
    base = run('paper-tuned', duration=20.0)
    doubled = run('paper-tuned', duration=20.0, u0=2.0)
    assert np.mean(doubled.amplitude) == pytest.approx(2 * np.mean(base.amplitude), rel=1e-3)
    assert doubled.period == pytest.approx(base.period, rel=1e-3)
    slow = run('paper-tuned', duration=40.0, tr=0.8, ta=1.0)
    assert slow.period == pytest.approx(2 * base.period, rel=2e-3)


def test_oscillation_condition():
    assert theory.oscillation_condition(0.05, 0.5, 2.0, 2.0)[0]
    ok, why = theory.oscillation_condition(0.4, 0.5, 4.0, 1.5)
    assert not ok and 'too weak' in why
    ok, why = theory.oscillation_condition(0.05, 0.5, 2.0, 3.5)
    assert not ok and 'too strong' in why


def lone_oscillator_period(tr, ta, b, a):
    net = MatsuokaNetwork([[0.0, -a], [-a, 0.0]], MatsuokaParams(tr, ta, b, 1.0))
    net.set_state([0.1, 0.0], [0.0, 0.0])
    t, U, _ = net.simulate(40.0, 1e-3)
    return analyse(t, outputs(U)[:, :1]).period


@pytest.mark.parametrize('tr, ta, b, a', [(0.05, 0.5, 2.0, 2.0), (0.1, 0.5, 2.5, 2.0), (0.25, 0.5, 2.5, 2.0)])
def test_frequency_approximation_against_a_lone_oscillator(tr, ta, b, a):
    measured = lone_oscillator_period(tr, ta, b, a)
    assert theory.period(tr, ta, b, a) == pytest.approx(measured, rel=0.25)


def test_inverse_picks_time_constants_for_a_target_period():
    tr, ta = theory.time_constants_for_period(1.5, ratio=10.0, b=2.5, a=2.0)
    assert ta / tr == pytest.approx(10.0)
    assert theory.period(tr, ta, 2.5, 2.0) == pytest.approx(1.5)
    # exact rescaling of the coupled network from a measured period
    base = run('paper-tuned', duration=20.0)
    tr2, ta2 = theory.scale_for_period(0.4, 0.5, base.period, 3.0)
    assert run('paper-tuned', duration=40.0, tr=tr2, ta=ta2).period == pytest.approx(3.0, rel=2e-3)
    with pytest.raises(ValueError):
        theory.time_constants_for_period(-1.0, 10.0, 2.0, 2.0)


def test_the_gaits_are_the_description_s_gait_names():
    from kamanbare_description.names import GAIT_NAMES
    from kamanbare_general_control.network import GAITS
    assert tuple(GAITS) == GAIT_NAMES
