"""scripts/run --offline (the scenario in process), --set validation and --list.

The offline runs are short (a few seconds of sim time on 2 shared cores); they check that the run
executes the scenario's mission and reports it, not how well the robot climbs.
"""

import dataclasses
import json

import pytest

from kamanbare_bringup import graph as gr
from kamanbare_evaluation import offline, runner
from kamanbare_sim.core import SimParams

NEW_FIELDS = ('falls', 'min_gripping_claws', 'slips', 'stalls_unreported', 'height_gain_m', 'climb_speed_mps',
              'descent_speed_mps', 'body_lengths_per_s')


def run_offline(tmp_path, name, *args):
    out = tmp_path / name
    code = runner.main(['--offline', '--out', str(out), *args])
    return code, json.loads((out / 'summary.json').read_text()), out


@pytest.mark.graph
def test_offline_walk_runs_the_mission_and_writes_the_summary(tmp_path):
    code, s, out = run_offline(tmp_path, 'walk', '--scenario', 'walk', '--set', 'distance=0.2')
    assert code == 0
    assert s['mode'] == 'offline' and s['scenario'] == 'walk' and s['mission_ok'] is True
    assert [st['command'] for st in s['mission_steps']] == ['set_gait', 'climb_to', 'inspect', 'stop']
    assert s['ended_by'] == 'mission done' and s['final_state'] == 'idle'
    assert s['values'] == {'distance': 0.2, 'speed': 0.1} or s['values']['distance'] == 0.2
    for key in NEW_FIELDS:
        assert key in s, key
    assert isinstance(s['falls'], int) and isinstance(s['slips'], int) and isinstance(s['stalls_unreported'], int)
    assert s['min_gripping_claws'] is None            # flat ground: no bark to grip
    assert s['climb_speed_mps'] is not None and s['body_lengths_per_s'] is not None
    assert s['estimated_height']['max_m'] >= 0.18      # the climb_to step ended at its target (tolerance 0.02)
    assert any(r['trigger'] == 'request' for r in s['inspections'])
    assert s['plots'] == ['cpg_output.png', 'gait.png', 'joint_tracking.png', 'height.png']
    for name in s['plots']:
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # deterministic for a seed: the same run gives the same figures
    code2, s2, _ = run_offline(tmp_path, 'walk2', '--scenario', 'walk', '--set', 'distance=0.2')
    assert code2 == 0
    for key in ('forward_m', 'height_gain_m', 'body_lengths_per_s', 'mission_steps', 'inspections'):
        assert s2[key] == s[key], key


@pytest.mark.graph
def test_offline_wall_reports_grips_and_climb_speed(tmp_path):
    code, s, _ = run_offline(tmp_path, 'wall', '--scenario', 'wall', '--duration', '6', '--set', 'height=0.05',
                             '--set', 'inspect_every=0.05')
    assert s['ended_by'] in ('duration 6 s of sim time', 'mission done', 'mission failed')
    assert code == (0 if s['mission_ok'] else 1)
    assert s['arguments']['world'] == 'wall' and s['values'].get('claw_hold_force') is None
    assert s['mission_steps'][0]['command'] == 'set_gait'
    assert isinstance(s['min_gripping_claws'], int) and 0 <= s['min_gripping_claws'] <= 4
    assert s['climb_speed_mps'] is not None            # Mission Control was climbing for a while
    assert s['falls'] == len(s['fall_events']) and s['slips'] == sum(s['slips_per_claw'].values())
    assert s['stalls_unreported'] == sum(not e['reported'] for e in s['stall_events'])
    assert s['claw_states_end'] and set(s['claw_states_end']) == {'claw1', 'claw2', 'claw3', 'claw4'}


def test_yaw_rate_goes_into_cmd_vel_angular_z_while_moving():
    ctl = offline.controller_from({})
    mc = offline.LocalMissionControl({'yaw_rate_rps': 0.2, 'speed_mps': 0.05}, ctl, offline.LocalInspection({}))
    assert mc.cmd_vel() == (0.0, 0.0)                  # idle: standing still
    mc.command(json.dumps({'id': 1, 'command': 'climb_to', 'args': {'height': 0.5}}), 0.0)
    assert mc.replies[1]['result']['state'] == 'climbing'
    assert mc.cmd_vel() == (0.05, 0.2)


@pytest.mark.parametrize('args, message', [
    (['--set', 'bogus=1'], '--set bogus: not an argument or a value'),
    (['--set', 'tree_radius=-1'], '--set tree_radius=-1: below the minimum 0.03'),
    (['--set', 'start_gripped=maybe'], 'expected true or false'),
    (['--set', 'missing_fraction=lots'], 'expected a number'),
    (['--set', 'world=moon'], 'expected one of flat, slope, wall, tree'),
    (['--set', 'distance=1'], '--set distance: scenario wall does not use it'),
    (['--set', 'speed'], 'expected NAME=VALUE'),
    (['--scenario', 'moon'], 'unknown scenario'),
])
def test_bad_set_names_and_values_are_one_line_errors(tmp_path, capsys, args, message):
    for mode in (['--offline'], []):           # both modes refuse before anything starts
        code = runner.main([*mode, '--scenario', 'wall', *args, '--out', str(tmp_path / 'x')])
        err = capsys.readouterr().err.strip()
        assert code == 2 and message in err and len(err.splitlines()) == 1, err
        assert not (tmp_path / 'x').exists()


@pytest.mark.parametrize('name, value', [('start_on_ground', 'true'), ('start_distance', '0.3'),
                                         ('claw_shear_force', '30'), ('claw_pull_force', '20')])
def test_sim_values_reach_the_sim_or_are_refused(tmp_path, capsys, name, value):
    """A sim value sets its SimParams field where this sim has it, and is an error where it does not."""
    plan = gr.resolve(gr.load_graph(), 'wall', {name: gr.parse_value(value)}, resolve_files=False)
    params = plan.node('sim').parameters
    assert name in params
    try:
        part, field = offline.sim_target(name)
    except offline.OfflineError:
        code = runner.main(['--offline', '--scenario', 'wall', '--set', f'{name}={value}',
                            '--out', str(tmp_path / 'x')])
        assert code == 2 and f'sim parameter {name}: this sim has no such setting' in capsys.readouterr().err
        return
    sp = offline.sim_params(params)
    holder = {'sim': sp, 'world': sp.world, 'claw': sp.claw}[part]
    assert getattr(holder, field) == params[name]


def test_sim_params_follow_the_sim_node_names():
    sp = offline.sim_params({'world': 'tree', 'tree_radius': 0.4, 'claw_hold_force': 33.0, 'seed': 5,
                             'missing_fraction': 0.2, 'patch_seed': 7, 'start_gripped': False, 'lockstep': True})
    assert (sp.world.name, sp.world.tree_radius, sp.claw.hold_force, sp.seed) == ('tree', 0.4, 33.0, 5)
    assert (sp.world.missing_fraction, sp.world.patch_seed, sp.start_gripped) == (0.2, 7, False)
    with pytest.raises(offline.OfflineError, match='sim parameter warp_drive'):
        offline.sim_params({'warp_drive': 1.0})
    assert dataclasses.is_dataclass(sp) and isinstance(sp, SimParams)
    with pytest.raises(offline.OfflineError, match='general_control parameter'):
        offline.controller_from({'no_such_gain': 1.0})
    with pytest.raises(offline.OfflineError, match='mission_control parameter'):
        offline.mission_from({'no_such_limit': 1.0})


def test_list_shows_every_settable_value_with_default_and_meaning(capsys):
    assert runner.main(['--list']) == 0
    text = capsys.readouterr().out
    for name, spec in gr.value_specs(gr.load_graph()).items():
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(f'{name}:'))
        assert spec.help in line and 'default' in line, line
    for scenario in ('walk', 'trunk', 'wall (default)', 'slope', 'slope45', 'idle'):
        assert f'  {scenario}:' in text
    assert runner.main(['--list', '--scenario', 'wall', '--set', 'height=0.5']) == 0
    text = capsys.readouterr().out
    assert 'height = 0.5: climb target' in text and 'inspect_every = 0.1' in text
    assert '    distance =' not in text               # the walk's value: not one wall uses


def test_unset_values_are_not_passed_and_set_ones_keep_their_type():
    graph = gr.load_graph()
    sim = gr.resolve(graph, 'trunk', resolve_files=False).node('sim').parameters
    unset = {'start_on_ground', 'start_distance', 'claw_shear_force', 'claw_pull_force', 'claw_hold_force'}
    assert not unset & set(sim)
    assert sim['world'] == 'tree'
    plan = gr.resolve(graph, 'trunk', {'tree_radius': 1, 'patch_seed': 4, 'missing_fraction': 0.2, 'speed': 0.08,
                                       'yaw_rate': 0.3}, resolve_files=False)
    sim = plan.node('sim').parameters
    assert sim['tree_radius'] == 1.0 and isinstance(sim['tree_radius'], float)
    assert sim['patch_seed'] == 4 and sim['missing_fraction'] == 0.2
    assert plan.node('mission_control').parameters['yaw_rate_rps'] == 0.3
    assert plan.mission[0].args == {'gait': 'walk', 'speed': 0.08}
