"""The shipped parameter sets (kamanbare_tuning/config) name only general_control parameters, inside
the ranges the node declares, and the offline runs take them."""

import pathlib

import pytest

from kamanbare_general_control.network import CpgConfig
from kamanbare_general_control.theory import oscillation_condition
from kamanbare_tuning import climb, sweep

CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src' / 'kamanbare_tuning' / 'config'


@pytest.fixture(scope='module')
def declared():
    node = pytest.importorskip('kamanbare_general_control.general_control_node')
    return {**node.FLOAT_PARAMS, **node.INT_PARAMS}


@pytest.mark.parametrize('name', ['climb-tuned.yaml', 'cpg-tuned.yaml'])
def test_parameter_sets_are_general_control_parameters_in_range(name, declared):
    params = climb.load_params(CONFIG / name)
    for key, value in params.items():
        if key == 'gait':
            continue
        assert key in declared, key
        lo, hi = declared[key][2]
        assert lo <= value <= hi, (key, value)


def test_the_climbing_set_goes_into_offline_runs():
    params = climb.load_params(CONFIG / 'climb-tuned.yaml')
    assert set(params) <= set(climb.SPACE)
    cases = sweep.make_cases(['wall'], [0], fixed=climb.to_controller(params), duration=2.0)
    assert cases[0]['controller']['duty_factor'] == params['foot_duty_factor']
    assert cases[0]['controller']['stride'] == params['stride']


def test_the_cpg_set_is_inside_the_oscillation_condition():
    p = climb.load_params(CONFIG / 'cpg-tuned.yaml')
    cfg = CpgConfig(p['tr'], p['ta'], p['b'], p['u0'], -p['w_intra'], -p['w_inter'])
    assert oscillation_condition(cfg.tr, cfg.ta, cfg.b, cfg.a)[0]
