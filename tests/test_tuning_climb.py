"""kamanbare-tune climb on a tiny budget: the machinery, not the optimum. The best result is
feasible, its score is what a fresh run of its settings gives, and a repeated search takes every
run from its journal."""

import pytest

from kamanbare_tuning import climb
from kamanbare_tuning.execution import LocalExecutor
from kamanbare_tuning.sweep import run_sweep


class Counting:
    """A real local executor that counts the cases it is given."""

    def __init__(self, inner):
        self.inner, self.name, self.cases = inner, inner.name, 0

    def map(self, fn, cases, progress=True, desc=''):
        cases = list(cases)
        self.cases += len(cases)
        return self.inner.map(fn, cases, progress=False)


PROBLEM = climb.ClimbProblem(scenarios=('wall',), seeds=(0,), duration=2.0, names=('stride', 'foot_duty_factor'))


@pytest.fixture(scope='module')
def searched(tmp_path_factory):
    path = tmp_path_factory.mktemp('climb') / 'runs.jsonl'
    with LocalExecutor(2) as inner:
        ex = Counting(inner)
        result = climb.tune(PROBLEM, ex, budget=3, popsize=2, seed=1, journal=climb.Journal(path))
    return result, ex.cases, path


def test_tiny_search_finds_a_feasible_set_whose_score_a_rerun_reproduces(searched):
    result, cases, _path = searched
    assert cases == 3                               # the start and one generation of two, one run each
    assert result.evaluations == 3
    best = result.best
    assert best.feasible
    assert best.cost <= result.before.cost
    assert best.worst('falls', max) == 0 and best.worst('min_gripping_claws') >= climb.MIN_CLAWS
    fresh = run_sweep(PROBLEM.cases({n: best.params[n] for n in PROBLEM.names}), LocalExecutor(1), progress=False)
    assert climb.score_rows(best.params, fresh).score == best.score
    assert set(best.params) == {'stride', 'foot_duty_factor'}
    for name, value in best.params.items():
        assert climb.SPACE[name][1] <= value <= climb.SPACE[name][2]


def test_a_repeated_search_takes_its_runs_from_the_journal(searched):
    result, _cases, path = searched
    with LocalExecutor(1) as inner:
        ex = Counting(inner)
        again = climb.tune(PROBLEM, ex, budget=3, popsize=2, seed=1, journal=climb.Journal(path))
    assert ex.cases == 0
    assert again.best.params == result.best.params and again.best.score == result.best.score


def test_the_parameter_file_round_trips(searched, tmp_path):
    result, _cases, _path = searched
    path = tmp_path / 'climb.yaml'
    path.write_text(climb.params_yaml(result, PROBLEM, 'kamanbare-tune climb ...'))
    params = climb.load_params(path)
    assert params == result.best.params
    ctl = climb.to_controller(params)
    assert ctl == {'stride': params['stride'], 'duty_factor': params['foot_duty_factor']}
    assert 'before (defaults)' in climb.table(result, PROBLEM)
    with LocalExecutor(2) as ex:
        climb.check(result, PROBLEM, [1], ex, progress=False)
    seeds, before, after = result.check
    assert seeds == (1,) and [r['seed'] for r in after.rows] == [1]
    assert before.params == result.before.params and after.params == result.best.params
    assert 'after (tuned), check seeds 1' in climb.table(result, PROBLEM)
    assert '#   on seeds 1' in climb.params_yaml(result, PROBLEM, 'kamanbare-tune climb ...')


def test_bad_settings_are_refused(tmp_path):
    with pytest.raises(ValueError, match='free settings'):
        climb.ClimbProblem(names=('nope',)).validate()
    with pytest.raises(ValueError, match='budget'):
        climb.tune(PROBLEM, LocalExecutor(1), budget=2, popsize=2)
    with pytest.raises(ValueError, match='run setting'):
        climb.to_controller({'speed': 0.1})
    bad = tmp_path / 'bad.yaml'
    bad.write_text('other_node:\n  ros__parameters:\n    stride: 0.05\n')
    with pytest.raises(ValueError, match='no ros__parameters'):
        climb.load_params(bad)
