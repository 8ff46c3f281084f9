"""Test-session set-up shared by every package's tests.

* Every test session reserves its own ROS_DOMAIN_ID (domain_coordinator) and keeps discovery on
  this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), so parallel sessions never see each other.
* ``launch`` starts a real process (a node, a tool), remembers its PID and ends it at teardown:
  SIGINT, then SIGTERM, then SIGKILL, each with a deadline. Output is kept in a log file and
  printed when a test fails.
* ``ros`` gives the test its own rclpy context, node and executor, with ``spin_until``.
* Every test gets exactly one kind marker (``unit``, ``node``, ``graph``; pyproject.toml): its own
  (``pytestmark`` or a decorator), else ``graph`` under ``tests/``, else ``node`` when it uses the
  ``launch`` or ``ros`` fixture, else ``unit``. Two kind markers on one test are a collection error.
  ``scripts/test --fast`` runs ``-m "unit or node"``.

The helpers themselves (executables, processes, ``wait_for``) are in the installed package
``kamanbare_testing``, which package tests import directly.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import sys

import pytest

import kamanbare_testing as kt

ROOT = pathlib.Path(__file__).resolve().parent
GRAPH_TESTS = ROOT / 'tests'
KINDS = ('unit', 'node', 'graph')
_domain_cm = None


def pytest_configure(config):
    global _domain_cm
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_PYTHON_CHECK_FIELDS', '1')
    if 'KAMANBARE_TEST_DOMAIN' in os.environ:
        os.environ['ROS_DOMAIN_ID'] = os.environ['KAMANBARE_TEST_DOMAIN']
        return
    try:
        import domain_coordinator
    except ImportError:  # a system ROS install without the package: fall back on the PID
        os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)
        return
    _domain_cm = domain_coordinator.domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(_domain_cm.__enter__())


def kind_of(item) -> str:
    """The test's kind marker: its own, else by where it is and which fixtures it uses."""
    own = sorted({m.name for m in item.iter_markers() if m.name in KINDS})
    if len(own) > 1:
        raise pytest.UsageError(f'{item.nodeid}: more than one kind marker ({", ".join(own)}); give it exactly one '
                                f'of {", ".join(KINDS)}')
    if own:
        return own[0]
    if GRAPH_TESTS in pathlib.Path(str(item.path)).resolve().parents:
        return 'graph'
    if {'launch', 'ros'} & set(getattr(item, 'fixturenames', ())):
        return 'node'
    return 'unit'


def pytest_collection_modifyitems(config, items):
    for item in items:
        kind = kind_of(item)
        if not any(m.name == kind for m in item.iter_markers()):
            item.add_marker(getattr(pytest.mark, kind))
        kinds = {m.name for m in item.iter_markers() if m.name in KINDS}
        if len(kinds) != 1:
            raise pytest.UsageError(f'{item.nodeid}: kind markers {sorted(kinds)}; it needs exactly one of '
                                    f'{", ".join(KINDS)}')


def pytest_unconfigure(config):
    if _domain_cm is not None:
        _domain_cm.__exit__(None, None, None)


def executable(package: str, name: str) -> list:
    """Command that ``ros2 run <package> <name>`` would run, from the colcon install."""
    try:
        return kt.executable(package, name)
    except kt.ExecutableMissing as e:
        pytest.fail(f'{e}')


child_env = kt.child_env
Launched = kt.Launched


@pytest.fixture
def launch(tmp_path, request):
    procs = kt.Processes(tmp_path)
    yield procs.start
    failed = getattr(request.node, 'rep_call', None) is not None and request.node.rep_call.failed
    for item in procs.stop_all():
        if failed:
            sys.stderr.write(f'\n----- output of {item.name} (pid {item.pid}) -----\n{item.output()[-6000:]}\n')


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, 'rep_' + rep.when, rep)


RosHarness = kt.RosHarness


@pytest.fixture
def ros():
    h = RosHarness()
    yield h
    h.close()


def has_tool(name: str) -> bool:
    return shutil.which(name) is not None
