"""The launch file reads the same graph description as the runner, and imports without launch.

What ros2 launch does with it (restarts, required nodes, the recorder stopped last, SIGINT) is
checked with the real Jazzy launch in tests/test_ros2cli.py.
"""

import importlib.util
import pathlib
import sys

import pytest

from kamanbare_bringup import graph as gr

LAUNCH_FILE = pathlib.Path(__file__).resolve().parents[1] / 'launch' / 'kamanbare.launch.py'
GRAPH_FILE = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'graph.yaml'


def load_launch_module():
    spec = importlib.util.spec_from_file_location('kamanbare_launch_under_test', LAUNCH_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_launch_file_imports_without_launch_installed(monkeypatch):
    for name in ('launch', 'launch_ros', 'launch.actions', 'launch_ros.actions'):
        monkeypatch.setitem(sys.modules, name, None)          # any import of them now fails
    mod = load_launch_module()
    assert callable(mod.generate_launch_description)
    assert set(mod.launch_arguments(gr.load_graph(GRAPH_FILE))) >= {
        'namespace', 'scenario', 'out', 'nodes', 'world', 'gui', 'record', 'comm_port', 'real_time_factor'}
    with pytest.raises(ImportError):
        mod.generate_launch_description()


def test_launch_nodes_are_the_runners_nodes(tmp_path):
    if gr.package_prefix('kamanbare_general_control') is None:
        pytest.skip('workspace not sourced (AMENT_PREFIX_PATH)')
    mod = load_launch_module()
    entries = mod.node_entries({'namespace': '/kamanbare2', 'world': 'wall', 'gui': 'false', 'record': 'true',
                                'scenario': 'walk', 'out': str(tmp_path)}, GRAPH_FILE)
    plan = gr.resolve(gr.load_graph(GRAPH_FILE), 'walk', {'world': 'wall', 'real_time_factor': 1.0},
                      run_dir=tmp_path, namespace='/kamanbare2')
    assert [(e['package'], e['executable']) for e in entries] == [(n.package, n.executable) for n in plan.nodes]
    for e, n in zip(entries, plan.nodes):
        assert e['namespace'] == '/kamanbare2'
        assert e['parameters'] == [str(f) for f in n.params_files] + [n.all_parameters()]
        assert e['arguments'] == n.arguments
        assert 'respawn' not in e            # restarts follow the graph's policy, not launch's respawn
    sim = next(e for e in entries if e['executable'] == 'sim')
    assert sim['parameters'][-1]['world'] == 'wall' and sim['parameters'][-1]['use_sim_time'] is False
    mc = next(e for e in entries if e['executable'] == 'mission_control')
    assert mc['parameters'][-1]['use_sim_time'] is True
    comm = next(e for e in entries if e['executable'] == 'communication')
    assert comm['parameters'][-1]['port'] == 0              # any free port unless comm_port:= says otherwise
    assert comm['parameters'][-1]['port_file'] == str(tmp_path / 'communication.port')
    gc = next(e for e in entries if e['executable'] == 'general_control')
    assert gc['parameters'][0].endswith('share/kamanbare_general_control/config/general_control.yaml')
    rec = [e for e in mod.node_entries({'record': 'false', 'scenario': 'walk', 'out': str(tmp_path)}, GRAPH_FILE)]
    assert 'kamanbare-bag' not in [e['executable'] for e in rec]


def test_launch_arguments_override_the_graph(tmp_path):
    if gr.package_prefix('kamanbare_general_control') is None:
        pytest.skip('workspace not sourced (AMENT_PREFIX_PATH)')
    mod = load_launch_module()
    entries = mod.node_entries({'scenario': 'walk', 'out': str(tmp_path), 'comm_port': '7811', 'gui': 'false',
                                'real_time_factor': '0.0', 'nodes': 'recorder, sim,communication'}, GRAPH_FILE)
    assert [e['executable'] for e in entries] == ['kamanbare-bag', 'sim', 'communication']
    assert entries[2]['parameters'][-1]['port'] == 7811
    assert entries[1]['parameters'][-1]['real_time_factor'] == 0.0
    assert [e['exec_name'] for e in entries] == ['recorder', 'sim', 'communication']
    assert 'name' not in entries[1]                # nodes keep their own names, as under the runner
    with pytest.raises(gr.GraphError, match='no graph node simulator'):
        mod.node_entries({'scenario': 'walk', 'out': str(tmp_path), 'nodes': 'simulator'}, GRAPH_FILE)
    with pytest.raises(gr.GraphError, match='unknown scenario'):
        mod.node_entries({'scenario': 'moon', 'out': str(tmp_path)}, GRAPH_FILE)


def test_gui_without_a_display_is_refused_with_the_reason():
    with pytest.raises(gr.GraphError, match='DISPLAY is not set'):
        gr.check_display({'gui': True}, environ={})
    gr.check_display({'gui': True}, environ={'DISPLAY': ':0'})
    gr.check_display({'gui': False}, environ={})
