"""The launch file reads the same graph description as the runner, and imports without launch.

PyPI has no launch/launch_ros, so the Jazzy API is stood in for by recording fakes of exactly the
names the file uses (LaunchDescription, DeclareLaunchArgument, OpaqueFunction, LaunchConfiguration,
launch_ros.actions.Node); the test checks what the file would hand to them.
"""

import importlib.util
import pathlib
import sys
import types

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
    assert set(mod.ARGUMENTS) >= {'namespace', 'world', 'gui', 'record'}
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
        assert e['respawn'] == (n.restart.mode != 'never')
    sim = next(e for e in entries if e['executable'] == 'sim')
    assert sim['parameters'][-1]['world'] == 'wall' and sim['parameters'][-1]['use_sim_time'] is True
    gc = next(e for e in entries if e['executable'] == 'general_control')
    assert gc['parameters'][0].endswith('share/kamanbare_general_control/config/general_control.yaml')
    rec = [e for e in mod.node_entries({'record': 'false', 'scenario': 'walk', 'out': str(tmp_path)}, GRAPH_FILE)]
    assert 'kamanbare-bag' not in [e['executable'] for e in rec]


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def test_generate_launch_description_builds_nodes_with_the_jazzy_api(monkeypatch, tmp_path):
    if gr.package_prefix('kamanbare_general_control') is None:
        pytest.skip('workspace not sourced (AMENT_PREFIX_PATH)')
    fake = {}
    for name in ('launch', 'launch.actions', 'launch.substitutions', 'launch_ros', 'launch_ros.actions'):
        fake[name] = types.ModuleType(name)
        monkeypatch.setitem(sys.modules, name, fake[name])
    fake['launch'].LaunchDescription = lambda actions: list(actions)
    fake['launch.actions'].DeclareLaunchArgument = type('DeclareLaunchArgument', (_Recorded,), {})
    fake['launch.actions'].OpaqueFunction = type('OpaqueFunction', (_Recorded,), {})
    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context.values[self.name]

    fake['launch.substitutions'].LaunchConfiguration = LaunchConfiguration
    fake['launch_ros.actions'].Node = type('Node', (_Recorded,), {})
    mod = load_launch_module()
    ld = mod.generate_launch_description()
    declared = {a.args[0]: a.kwargs['default_value'] for a in ld if type(a).__name__ == 'DeclareLaunchArgument'}
    assert declared['namespace'] == '/kamanbare' and declared['record'] == 'true'
    opaque = [a for a in ld if type(a).__name__ == 'OpaqueFunction']
    assert len(opaque) == 1
    values = dict(declared, out=str(tmp_path), scenario='trunk')

    class Context:
        pass

    context = Context()
    context.values = values
    nodes = opaque[0].kwargs['function'](context)
    assert [n.kwargs['executable'] for n in nodes] == ['kamanbare-bag', 'sim', 'actuators_control', 'general_control',
                                                        'environmental_inspection', 'mission_control', 'communication']
    sim = nodes[1].kwargs
    assert sim['package'] == 'kamanbare_sim' and sim['name'] == 'sim' and sim['namespace'] == '/kamanbare'
    assert sim['parameters'][-1]['world'] == 'tree'        # the trunk scenario's world
    assert 'name' not in nodes[0].kwargs                   # the recorder names itself (--node-name)
