"""Test support shared by the Kamanbaré packages' tests (no import from the repository root).

* ``executable(package, name)``: the command ``ros2 run <package> <name>`` runs, found on the ament
  prefixes (``AMENT_PREFIX_PATH``, set by the workspace's setup files).
* ``child_env(**extra)``: the environment for a process a test starts.
* ``Processes``: starts processes with their output in a log file, remembers their PIDs and ends
  exactly those (``Launched.stop``: SIGINT, then SIGTERM, then SIGKILL, each with a deadline).
* ``wait_for(predicate, timeout, what)``: polls until the predicate is true; the only wait.
* ``RosHarness``: an rclpy context, probe node and executor with ``spin_until`` and ``call``.
"""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import time


class ExecutableMissing(LookupError):
    """A package's executable is not installed (the workspace is not built)."""


def executable(package: str, name: str) -> list:
    """The command ``ros2 run <package> <name>`` would run, from the installed workspace."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for prefix in prefixes:
        path = pathlib.Path(prefix) / 'lib' / package / name
        if path.exists():
            return [str(path)]
    raise ExecutableMissing(f'{package}/{name} is not installed on any ament prefix '
                            f'({", ".join(prefixes) or "AMENT_PREFIX_PATH is empty"}): build the workspace '
                            '(scripts/setup) and source its setup file (. scripts/env.sh)')


def child_env(**extra) -> dict:
    """The environment for a child process: this one, unbuffered output, plus ``extra``."""
    env = dict(os.environ)
    # a process of this venv starting another must let the wheels' bootstrapper run again
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env['PYTHONUNBUFFERED'] = '1'
    env.update({k: str(v) for k, v in extra.items()})
    return env


def wait_for(predicate, timeout: float, what: str = 'condition', poll: float = 0.05, on_poll=None):
    """Poll ``predicate`` until it returns a true value (returned) or ``timeout`` wall seconds pass
    (AssertionError naming ``what``). ``on_poll`` runs before each check (e.g. spinning a node)."""
    deadline = time.monotonic() + timeout
    while True:
        if on_poll is not None:
            on_poll()
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
        if on_poll is None:
            time.sleep(poll)


class Launched:
    """A started process, its name and its log file."""

    def __init__(self, proc: subprocess.Popen, name: str, log: pathlib.Path):
        self.proc, self.name, self.log = proc, name, log

    @property
    def pid(self):
        return self.proc.pid

    def output(self) -> str:
        return self.log.read_text(errors='replace') if self.log.exists() else ''

    def wait_output(self, text: str, timeout: float, what: str | None = None) -> str:
        """Wait until ``text`` is in the output (or the process ended without it: AssertionError)."""
        def seen():
            out = self.output()
            if text in out:
                return out
            if self.proc.poll() is not None:
                out = self.output()
                if text in out:
                    return out
                raise AssertionError(f'{self.name} ended (exit code {self.proc.returncode}) before printing '
                                     f'{text!r}:\n{out[-3000:]}')
            return None
        return wait_for(seen, timeout, what or f'{self.name} to print {text!r}')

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


class Processes:
    """Processes started for one test, each with its log file in ``log_dir``; ``stop_all`` ends them."""

    def __init__(self, log_dir):
        self.log_dir = pathlib.Path(log_dir)
        self.started: list[Launched] = []

    def start(self, cmd, name=None, env=None, **popen) -> Launched:
        name = name or pathlib.Path(cmd[0]).name
        log = self.log_dir / f'{name}-{len(self.started)}.log'
        with open(log, 'wb') as fh:
            proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    env=env or child_env(), **popen)
        item = Launched(proc, name, log)
        self.started.append(item)
        return item

    __call__ = start

    def stop_all(self) -> list:
        """End every started process, the last started first; returns them in that order."""
        done = []
        for item in reversed(self.started):
            item.stop()
            done.append(item)
        return done


class RosHarness:
    """An rclpy context + node for a test, with deadline-based spin helpers."""

    def __init__(self, name: str | None = None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name or f'test_probe_{os.getpid()}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_once(self, timeout: float = 0.05):
        self.executor.spin_once(timeout_sec=timeout)

    def spin_until(self, predicate, timeout: float, what: str = 'condition'):
        return wait_for(predicate, timeout, what, on_poll=self.spin_once)

    def spin_for(self, seconds: float):
        """Spin for a fixed wall time: only to let messages flow for a while, never to wait for readiness."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.spin_once()

    def call(self, client, request, timeout: float = 10.0):
        self.spin_until(lambda: client.service_is_ready(), timeout, f'service {client.srv_name}')
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'reply from {client.srv_name}')
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)
