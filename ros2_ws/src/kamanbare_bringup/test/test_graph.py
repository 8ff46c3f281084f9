"""The graph description (config/graph.yaml) and its resolution, without ROS."""

import copy
import pathlib

import pytest

from kamanbare_bringup import graph as gr

GRAPH_FILE = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'graph.yaml'
NODES = ['recorder', 'sim', 'actuators_control', 'general_control', 'state_publisher', 'environmental_inspection',
         'mission_control', 'communication']


@pytest.fixture
def graph():
    return gr.load_graph(GRAPH_FILE)


def test_the_shipped_graph_has_every_node_and_scenario(graph):
    plan = gr.resolve(graph, 'walk', run_dir='/tmp/run', resolve_files=False)
    assert [n.name for n in plan.nodes] == NODES
    assert {'walk', 'trunk', 'wall'} <= set(graph['scenarios'])
    assert graph['default_scenario'] == 'wall'
    for name in graph['scenarios']:
        gr.resolve(graph, name, run_dir='/tmp/run', resolve_files=False)    # every scenario resolves
    for n in plan.nodes:
        args = n.ros_args()
        assert args[:3] == ['--ros-args', '-r', '__ns:=/kamanbare']
        assert ('-p', f'use_sim_time:={"false" if n.name in ("recorder", "sim") else "true"}') in zip(args, args[1:])
        assert n.ready, f'{n.name} has no readiness check'
    assert plan.node('recorder').role == 'recorder'
    assert plan.node('recorder').arguments[:4] == ['record', '--all', '--output', '/tmp/run/bag']
    assert plan.node('sim').required and plan.node('sim').restart.mode == 'never'
    assert plan.node('general_control').params_files == ['kamanbare_general_control/config/general_control.yaml']


def test_parameter_files_resolve_to_installed_files(graph):
    if gr.package_prefix('kamanbare_general_control') is None:
        pytest.skip('workspace not sourced (AMENT_PREFIX_PATH)')
    plan = gr.resolve(graph, 'walk', run_dir='/tmp/run')
    for n in plan.nodes:
        for f in n.params_files:
            assert pathlib.Path(f).is_file()
        assert gr.executable_path(n.package, n.executable).exists()


def test_placeholders_keep_types_and_overrides_take_the_default_type(graph):
    plan = gr.resolve(graph, 'trunk', {'gui': 'true', 'real_time_factor': 1, 'height': 0.5}, run_dir='/r')
    sim = plan.node('sim')
    assert sim.parameters['gui'] is True
    assert sim.parameters['real_time_factor'] == 1.0 and isinstance(sim.parameters['real_time_factor'], float)
    assert sim.parameters['world'] == 'tree' and sim.parameters['start_height'] == 0.5
    assert ('-p', 'real_time_factor:=1.0') in zip(sim.ros_args(), sim.ros_args()[1:])
    assert plan.node('communication').parameters['port_file'] == '/r/communication.port'
    climbs = [s.args['height'] for s in plan.mission if s.command == 'climb_to']
    assert climbs == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert gr.resolve(graph, 'walk', {'world': 'slope'}, resolve_files=False).node('sim').parameters['world'] == 'slope'


def test_unknown_overrides_and_scenarios_are_refused(graph):
    with pytest.raises(gr.GraphError, match='--set nonsense'):
        gr.resolve(graph, 'walk', {'nonsense': 1}, resolve_files=False)
    with pytest.raises(gr.GraphError, match='unknown scenario'):
        gr.resolve(graph, 'moon', resolve_files=False)


def test_record_off_drops_the_recorder(graph):
    plan = gr.resolve(graph, 'walk', {'record': False}, resolve_files=False)
    assert 'recorder' not in [n.name for n in plan.nodes]
    plan = gr.resolve(graph, 'walk', {'record': 'true'}, resolve_files=False)
    assert plan.nodes[0].name == 'recorder'


def test_walk_mission_steps(graph):
    plan = gr.resolve(graph, 'walk', {'distance': 0.3}, resolve_files=False)
    assert [(s.command, s.until, s.always) for s in plan.mission] == [
        ('set_gait', (), False), ('climb_to', ('holding',), False), ('inspect', ('holding',), False),
        ('stop', ('idle',), True)]
    assert plan.mission[1].args == {'height': 0.3}
    assert plan.mission[2].inspections == 1


def test_climb_inspect_descend_stages():
    steps = gr.climb_inspect_descend(0.25, 0.1, speed=0.03, timeout_per_m=100.0)
    assert [s.command for s in steps] == ['set_gait'] + ['climb_to', 'inspect'] * 3 + ['descend', 'stop']
    assert [s.args['height'] for s in steps if s.command == 'climb_to'] == [0.1, 0.2, 0.25]
    assert steps[0].args == {'gait': 'walk', 'speed': 0.03}
    assert steps[-2].always and steps[-1].always and not steps[1].always
    assert steps[1].timeout == pytest.approx(20.0)
    assert steps[1].target_tolerance == 0.05 and steps[1].retries == 3 and steps[2].target_tolerance is None
    with pytest.raises(gr.GraphError):
        gr.climb_inspect_descend(0.0, 0.1)


@pytest.mark.parametrize('mutate, message', [
    (lambda g: g['nodes'].append(dict(g['nodes'][1])), 'appears twice'),
    (lambda g: g['nodes'][2].update(restart='sometimes'), 'restart must be one of'),
    (lambda g: g['nodes'][2].update(ready={'topic': 'joint_states'}), 'needs its type'),
    (lambda g: g['nodes'][2].update(ready={'smoke': 1}), 'ready must name'),
    (lambda g: g['nodes'][2].update(colour='red'), 'unknown keys'),
    (lambda g: g['nodes'][2].pop('executable'), 'needs a executable'),
    (lambda g: g['scenarios']['walk'].update(nodes={'ghost': {}}), 'unknown node ghost'),
    (lambda g: g['scenarios']['walk'].update(mission=[{'args': {}}]), 'with a command'),
    (lambda g: g['scenarios']['walk'].update(mission={'template': 'teleport'}), 'template'),
    (lambda g: g.update(default_scenario='moon'), 'default_scenario'),
    (lambda g: g.update(nodes=[]), 'non-empty list'),
])
def test_invalid_graphs_are_refused_with_the_reason(graph, mutate, message):
    g = copy.deepcopy(graph)
    mutate(g)
    with pytest.raises(gr.GraphError, match=message):
        gr.check_graph(g)


def test_unknown_placeholder_is_an_error(graph):
    g = copy.deepcopy(graph)
    g['nodes'][1]['parameters']['world'] = '{planet}'
    with pytest.raises(gr.GraphError, match='planet'):
        gr.resolve(g, 'walk', resolve_files=False)


@pytest.mark.parametrize('mode, code, restarts, expected', [
    ('never', 1, 0, False),
    ('never', -9, 0, False),
    ('on-failure', 1, 0, True),
    ('on-failure', -9, 2, True),          # killed by a signal counts as a failure
    ('on-failure', 0, 0, False),          # a clean exit is not restarted
    ('on-failure', 1, 3, False),          # max_restarts used up
    ('always', 0, 0, True),
    ('always', 0, 3, False),
])
def test_restart_policy(mode, code, restarts, expected):
    assert gr.RestartPolicy(mode, max_restarts=3).should_restart(code, restarts) is expected


def test_restart_policy_validation():
    with pytest.raises(gr.GraphError):
        gr.RestartPolicy('maybe')
    with pytest.raises(gr.GraphError):
        gr.RestartPolicy('always', max_restarts=-1)


def test_parameter_formatting():
    assert gr.format_param(True) == 'true'
    assert gr.format_param(0.0) == '0.0'
    assert gr.format_param([0.0, 1.5]) == '[0.0,1.5]'
    assert gr.format_param('tree') == 'tree'
    assert gr.parse_value('1.5') == 1.5 and gr.parse_value('true') is True and gr.parse_value('tree') == 'tree'


def test_scenario_missions_are_files_beside_mission_control(graph):
    """The scenarios name missions in kamanbare_mission's share (found through the ament index);
    load_graph puts the file's steps in place."""
    path = gr.mission_path('walk')
    assert path.parent.name == 'missions' and path.parent.parent.name == 'kamanbare_mission'
    assert gr.mission_dirs()[0] == gr.package_prefix('kamanbare_mission') / 'share' / 'kamanbare_mission' / 'missions'
    assert graph['scenarios']['walk']['mission'] == gr.load_mission('walk')
    assert [st['command'] for st in graph['scenarios']['walk']['mission']] == ['set_gait', 'climb_to', 'inspect',
                                                                                'stop']
    assert graph['scenarios']['wall']['mission']['template'] == 'climb_inspect_descend'


def test_bad_mission_files_are_refused_with_the_reason(graph, tmp_path, monkeypatch):
    monkeypatch.setattr(gr, 'mission_dirs', lambda: [tmp_path])
    g = copy.deepcopy(graph)
    g['scenarios']['walk']['mission'] = 'nowhere'
    with pytest.raises(gr.GraphError, match=r'scenario walk: no mission file nowhere.yaml in .*\(have: \)'):
        gr.check_graph(g)
    (tmp_path / 'sloppy.yaml').write_text("uses: [speed]\nmission:\n  - {command: set_gait, args: {speed: '{sped}'}}\n")
    g['scenarios']['walk']['mission'] = 'sloppy'
    with pytest.raises(gr.GraphError, match=r"uses \['speed'\] but the mission takes \['sped'\]"):
        gr.check_graph(g)
    (tmp_path / 'extra.yaml').write_text('mission: []\nauthor: me\n')
    g['scenarios']['walk']['mission'] = 'extra'
    with pytest.raises(gr.GraphError, match='a mission file is a mapping'):
        gr.check_graph(g)
    g['scenarios']['walk']['mission'] = '../etc/passwd'
    with pytest.raises(gr.GraphError, match='letters, digits'):
        gr.check_graph(g)
    (tmp_path / 'short.yaml').write_text("uses: [speed]\nmission:\n  - {command: set_gait, args: {speed: '{speed}'}}\n"
                                         "  - {command: stop, until: idle, timeout: 5.0, always: true}\n")
    g['scenarios']['walk']['mission'] = 'short'
    plan = gr.resolve(g, 'walk', resolve_files=False)
    assert [s.command for s in plan.mission] == ['set_gait', 'stop'] and plan.mission[0].args['speed'] == 0.1


def test_plan_commands_start_a_part_of_the_graph_with_changes(graph, tmp_path):
    plan = gr.resolve(graph, 'walk', {'record': False}, run_dir=tmp_path)
    cmds = plan.commands(('general_control', 'sim'), {'general_control': {'cmd_vel_timeout': 0.0}})
    assert [name for name, _ in cmds] == ['sim', 'general_control']                  # the graph's start order
    gc = cmds[1][1]
    assert gc[0].endswith('lib/kamanbare_general_control/general_control') and 'cmd_vel_timeout:=0.0' in gc
    assert '__ns:=/kamanbare' in gc and 'use_sim_time:=true' in gc
    with pytest.raises(gr.GraphError, match='no node ghost in the plan'):
        plan.commands(('sim', 'ghost'))
