"""scripts/sweep: cases, the execution layer (local processes and a local two-worker Ray), the table."""

import csv
import math

import pytest

from kamanbare_tuning import sweep
from kamanbare_tuning.execution import Failed, LocalExecutor, make_executor


def test_grid_and_list_of_cases():
    grid = sweep.make_cases(['wall', 'trunk'], [0, 1], {'stride': [0.06, 0.08], 'speed': [0.02, 0.05, 0.08]},
                            duration=3.0)
    assert len(grid) == 2 * 2 * 3 * 2
    assert {c['controller']['stride'] for c in grid} == {0.06, 0.08}
    assert {c['speed'] for c in grid} == {0.02, 0.05, 0.08}
    assert all('speed' not in c['controller'] for c in grid)
    listed = sweep.make_cases(['wall'], [0], {'stride': [0.06, 0.08], 'duty_factor': [0.8, 0.85]}, zipped=True)
    assert [(c['controller']['stride'], c['controller']['duty_factor']) for c in listed] == [(0.06, 0.8), (0.08, 0.85)]


def test_settings_are_checked():
    assert sweep.parse_vary(['foot_duty_factor=0.8,0.9', 'settle_time=0.1']) == {
        'duty_factor': [0.8, 0.9], 'settle_time': [0.1]}
    with pytest.raises(ValueError, match='unknown setting'):
        sweep.parse_vary(['strde=0.1'])
    with pytest.raises(ValueError, match='NAME=V1'):
        sweep.parse_vary(['stride'])
    with pytest.raises(ValueError, match='same number of values'):
        sweep.make_cases(['wall'], [0], {'stride': [0.06, 0.08], 'lift': [0.03]}, zipped=True)
    with pytest.raises(ValueError, match='unknown scenario'):
        sweep.make_cases(['moon'], [0])
    assert sweep.main(['--vary', 'nope=1']) == 2


def test_local_executor_keeps_the_order_and_reports_failures():
    with LocalExecutor(2) as ex:
        out = ex.map(math.sqrt, [4.0, -1.0, 9.0], progress=False)
    assert out[0] == 2.0 and out[2] == 3.0
    assert isinstance(out[1], Failed) and 'math domain error' in out[1].error
    with pytest.raises(ValueError, match='jobs'):
        LocalExecutor(0)


CASES = dict(scenarios=['wall'], seeds=[0], vary={'stride': [0.06, 0.08]}, duration=1.5)


def strip(rows):
    """The rows without their wall-clock times."""
    return [{k: v for k, v in r.items() if k != 'wall_time_s'} for r in rows]


@pytest.fixture(scope='module')
def local_rows():
    cases = sweep.make_cases(**CASES)
    with make_executor(None, 2) as ex:
        return sweep.run_sweep(cases, ex, progress=False)


def test_sweep_runs_offline_and_writes_one_table(local_rows, tmp_path):
    assert [r['stride'] for r in local_rows] == [0.06, 0.08]
    for r in local_rows:
        assert r['error'] == '' and r['scenario'] == 'wall'
        assert r['falls'] == 0 and r['min_gripping_claws'] >= 3       # standing and starting on the wall
        assert math.isfinite(r['speed_mps'])
    # the same case in this process gives the same row: the runs are deterministic for a seed
    again = sweep.run_sweep(sweep.make_cases(**CASES)[:1], LocalExecutor(1), progress=False)[0]
    assert strip([again]) == strip(local_rows[:1])
    paths = sweep.write_table(local_rows, tmp_path)
    with open(paths[0]) as fh:
        table = list(csv.DictReader(fh))
    assert [float(r['stride']) for r in table] == [0.06, 0.08]
    assert {'speed_mps', 'falls', 'min_gripping_claws', 'seed', 'scenario'} <= set(table[0])
    sweep.plot(local_rows, ['stride'], tmp_path / 'sweep.png')
    assert (tmp_path / 'sweep.png').stat().st_size > 1000
    assert '| wall | 0.06 | 1 | 0 | 1/1 |' in sweep.summary(local_rows, ['stride'])


def test_sweep_on_a_local_two_worker_ray_gives_the_same_rows(local_rows):
    ray = pytest.importorskip('ray', reason='Ray is not installed (requirements.txt pins it)')
    if ray.is_initialized():
        ray.shutdown()
    with make_executor('local:2') as ex:
        assert 'Ray' in ex.name and '2 CPUs' in ex.name
        rows = sweep.run_sweep(sweep.make_cases(**CASES), ex, progress=False)
        failed = ex.map(math.sqrt, [-1.0], progress=False)
    assert not ray.is_initialized()
    assert isinstance(failed[0], Failed)
    assert strip(rows) == strip(local_rows)
