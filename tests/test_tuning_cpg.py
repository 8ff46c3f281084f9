"""kamanbare-tune cpg: the search stays inside the oscillation condition, measures what the project's
analysis measures, and beats the paper's tuned set on transient time at its period and amplitude."""

import numpy as np
import pytest

from kamanbare_general_control.analysis import analyse
from kamanbare_general_control.network import PRESETS, QuadrupedCpg, outputs
from kamanbare_tuning import cli
from kamanbare_tuning.cpg import CpgTarget, Encoding, circ_dist, inside, measure, parse_lags, tune

PAPER = PRESETS['paper-tuned']


@pytest.fixture(scope='module')
def paper_measured():
    """The paper-tuned set from the paper-like start, by the single-network integrator and analyse."""
    cpg = QuadrupedCpg(PAPER, 'walk', init='paper')
    t, U, _V = cpg.net.simulate(30.0, 1e-3)
    return analyse(t, outputs(U))


def test_batch_measurement_agrees_with_the_single_network_analysis(paper_measured):
    target = CpgTarget(2.0, 0.3, (0, 0.75, 0.5, 0.25))
    m = measure([PAPER], target, 30.0, 1e-3, record_every=1)[0][0]
    assert m.oscillating and m.settled
    assert m.period == pytest.approx(paper_measured.period, rel=1e-6)
    assert m.amplitude == pytest.approx(paper_measured.amplitude, rel=1e-6)
    assert m.transient == pytest.approx(paper_measured.transient_time, abs=1e-6)
    assert m.lags == pytest.approx(paper_measured.phase_lags, abs=1e-6)


def test_every_decoded_candidate_with_free_a_is_inside_the_oscillation_condition():
    rng = np.random.default_rng(3)
    enc = Encoding(PAPER)
    n_inside = 0
    for _ in range(2000):
        cfg, violation = enc.decode(rng.uniform(0, 1, 6))
        if violation == 0.0:
            n_inside += 1
            assert inside(cfg), cfg
        else:                                    # only when 1 + Tr/Ta >= 1 + b: no interval exists
            assert cfg.tr / cfg.ta >= cfg.b
    assert n_inside > 1000


def test_a_fixed_a_outside_the_condition_is_reported_as_a_violation():
    enc = Encoding(PAPER, free=('tr', 'ta'))
    cfg, violation = enc.decode(enc.encode(PAPER))   # the paper's a = 1 + Tr/Ta: on the boundary
    assert not inside(cfg) and violation > 0.0
    assert enc.encode(PAPER).shape == (2,)


def test_tuned_set_beats_the_paper_set_on_transient_at_its_period_and_amplitude(paper_measured):
    p = paper_measured
    target = CpgTarget(p.period, float(np.mean(p.amplitude)), tuple(p.phase_lags))
    result = tune(target, max_evals=160, seed=1)
    m = result.measured
    assert inside(result.config)
    assert m.oscillating and m.settled
    assert abs(m.period - target.period) / target.period < 0.01
    assert np.max(np.abs(np.array(m.amplitude) - target.amplitude)) / target.amplitude < 0.05
    assert np.max(circ_dist(m.lags, target.lags)) < 0.02
    assert m.transient < p.transient_time                  # the paper's set: about 8 s from this start
    # the reported figures are what a fresh measurement of the returned set gives
    again = measure([result.config], target, 30.0, 1e-3)[0][0]
    assert again.transient == pytest.approx(m.transient, abs=0.05)


def test_lags_are_parsed_or_refused():
    assert parse_lags('trot') == (0.0, 0.5, 0.5, 0.0)
    assert parse_lags('0,0.75,0.5,0.25') == (0.0, 0.75, 0.5, 0.25)
    with pytest.raises(ValueError, match='4 numbers'):
        parse_lags('0,0.5')
    with pytest.raises(ValueError, match='gait name'):
        parse_lags('gallop')


def test_cli_refuses_bad_input(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(['cpg', '--period', '-1', '--amplitude', '0.3'])
    assert e.value.code == 2
    assert cli.main(['cpg', '--period', '2', '--amplitude', '0.3', '--budget', '4']) == 2
    assert 'less than one generation' in capsys.readouterr().err
    assert cli.main(['cpg', '--period', '2', '--amplitude', '0.3', '--lags', '1,2']) == 1
    assert 'phase lags need 4 numbers' in capsys.readouterr().err


def test_the_search_split_over_worker_processes_takes_the_same_path():
    from kamanbare_tuning.execution import LocalExecutor
    target = CpgTarget(1.5, 0.3, (0, 0.75, 0.5, 0.25))
    alone = tune(target, max_evals=16, popsize=8, seed=2, duration=12.0)
    with LocalExecutor(2) as ex:
        split = tune(target, max_evals=16, popsize=8, seed=2, duration=12.0, executor=ex)
    assert split.config == alone.config and split.history == alone.history
