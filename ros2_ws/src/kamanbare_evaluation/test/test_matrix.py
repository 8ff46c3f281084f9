"""The scenario matrix's command line: settings for every run, checked before any run starts."""

import pytest

from kamanbare_evaluation import matrix


def test_settings_are_parsed_and_checked():
    got = matrix.parse_settings(['surface_from=references', 'max_stride=0.12', 'upper_hold=false'])
    assert got == {'surface_from': 'references', 'max_stride': 0.12, 'upper_hold': False}
    with pytest.raises(ValueError, match='unknown setting'):
        matrix.parse_settings(['no_such_setting=1'])
    with pytest.raises(ValueError, match='NAME=VALUE'):
        matrix.parse_settings(['max_stride'])


def test_a_bad_setting_stops_before_any_run(capsys):
    with pytest.raises(SystemExit) as e:
        matrix.main(['--scenarios', 'wall', '--set', 'no_such_setting=1'])
    assert e.value.code == 2
    assert 'unknown setting' in capsys.readouterr().err


def test_one_short_run_with_a_setting():
    rows = [matrix.one(dict(scenario='wall', speed=0.05, turn=0.0, seed=0, missing=0.0, duration=1.5,
                            controller={'surface_from': 'references'}))]
    assert rows[0]['min_gripping'] >= 3 and not rows[0]['fell']
    assert '| wall | +0.050 |' in matrix.table(rows)


def test_controller_settings_are_validated():
    from kamanbare_general_control.controller import ControllerParams
    for bad in (dict(felt_depth=-0.001), dict(fit_filter=0.0), dict(surface_from='guess')):
        with pytest.raises(ValueError):
            ControllerParams(leg_mapping='foot', surface='bark', **bad).validate()
    ControllerParams(leg_mapping='foot', surface='bark', felt_depth=0.0, surface_from='measured').validate()
