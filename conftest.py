"""Test-session set-up shared by every package's tests.

* Every test session reserves its own ROS_DOMAIN_ID (domain_coordinator) and keeps discovery on
  this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), so parallel sessions never see each other.
* ``launch`` starts a real process (a node, a tool), remembers its PID and ends it at teardown:
  SIGINT, then SIGTERM, then SIGKILL, each with a deadline. Output is kept in a log file and
  printed when a test fails.
* ``ros`` gives the test its own rclpy context, node and executor, with ``spin_until``.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parent
INSTALL = ROOT / 'ros2_ws' / 'install'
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


def pytest_unconfigure(config):
    if _domain_cm is not None:
        _domain_cm.__exit__(None, None, None)


def executable(package: str, name: str) -> list:
    """Command that runs ``ros2 run <package> <name>`` would run, from the colcon install."""
    path = INSTALL / package / 'lib' / package / name
    if not path.exists():
        pytest.fail(f'{path} is missing: run scripts/setup (colcon build) first')
    return [str(path)]


def child_env(**extra) -> dict:
    env = dict(os.environ)
    # a process of this venv starting another must let the wheels' bootstrapper run again
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env['PYTHONUNBUFFERED'] = '1'
    env.update({k: str(v) for k, v in extra.items()})
    return env


class Launched:
    def __init__(self, proc: subprocess.Popen, name: str, log: pathlib.Path):
        self.proc, self.name, self.log = proc, name, log

    @property
    def pid(self):
        return self.proc.pid

    def output(self) -> str:
        return self.log.read_text(errors='replace') if self.log.exists() else ''

    def stop(self, timeout: float = 10.0) -> int:
        """End the process (SIGINT, then SIGTERM, then SIGKILL) and return its exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        return self.proc.wait()


@pytest.fixture
def launch(tmp_path, request):
    started: list[Launched] = []

    def _launch(cmd, name=None, env=None, **popen):
        name = name or pathlib.Path(cmd[0]).name
        log = tmp_path / f'{name}-{len(started)}.log'
        fh = open(log, 'wb')
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=env or child_env(), **popen)
        fh.close()
        item = Launched(proc, name, log)
        started.append(item)
        return item

    yield _launch
    failed = getattr(request.node, 'rep_call', None) is not None and request.node.rep_call.failed
    for item in reversed(started):
        item.stop()
        if failed:
            sys.stderr.write(f'\n----- output of {item.name} (pid {item.pid}) -----\n{item.output()[-6000:]}\n')


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, 'rep_' + rep.when, rep)


class RosHarness:
    """An rclpy context + node for a test, with a deadline-based spin helper."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f'test_probe_{os.getpid()}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float, what: str = 'condition'):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            value = predicate()
            if value:
                return value
        raise AssertionError(f'timed out after {timeout:.0f} s waiting for {what}')

    def spin_for(self, seconds: float):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, client, request, timeout: float = 10.0):
        self.spin_until(lambda: client.service_is_ready(), timeout, f'service {client.srv_name}')
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'reply from {client.srv_name}')
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros():
    h = RosHarness()
    yield h
    h.close()


def has_tool(name: str) -> bool:
    return shutil.which(name) is not None
