"""The one ``main()`` of the project's rclpy nodes: init, spin, clean stop on SIGINT/SIGTERM."""

from __future__ import annotations

import os
import signal
import sys

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException
from rclpy.signals import uninstall_signal_handlers


class ShutdownSignals:
    """SIGINT/SIGTERM handling that survives a second signal during shutdown.

    A Ctrl-C in a terminal signals the whole process group, and ``ros2 launch`` forwards its own
    SIGINT as well, so a node often gets SIGINT twice. Install before ``rclpy.init`` (rclpy's
    handler, which shuts the context down and wakes the executor, then chains to this one). The
    first signal raises KeyboardInterrupt, except once ``spinning`` is set: a loop of
    ``spin_once(timeout)`` that checks ``rclpy.ok()`` ends by itself after rclpy's shutdown, and an
    exception raised inside a callback would be logged as a FATAL callback error by the
    EventsExecutor. Any later signal is ignored. :meth:`stopping` removes
    rclpy's handler (``try_shutdown`` leaves it installed, and a signal reaching it while the
    process exits crashed it with SIGSEGV) and ignores both signals from then on.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signalled = False
        self.spinning = False

    def install(self):
        for s in self.SIGNALS:
            signal.signal(s, self._on_signal)
        return self

    def _on_signal(self, signum, frame):
        if self.signalled:
            return
        self.signalled = True
        if not self.spinning:
            raise KeyboardInterrupt

    def stopping(self):
        self.signalled = True
        try:
            uninstall_signal_handlers()
        except Exception:  # noqa: BLE001 - none installed (SignalHandlerOptions.NO) or already removed
            pass
        for s in self.SIGNALS:
            signal.signal(s, signal.SIG_IGN)

EXECUTORS = ('events', 'single', 'multi')


def make_executor(kind: str | None = None, context=None):
    """The experimental EventsExecutor ('events', the default: about 40 % less CPU per tick than
    the SingleThreadedExecutor in the lockstep loop, measured), rclpy's SingleThreadedExecutor
    ('single') or MultiThreadedExecutor ('multi', two threads: each node's callbacks still one at a
    time, in its default callback group); default: $KAMANBARE_EXECUTOR, else 'events'. ValueError
    for another name.

    Spin it with ``spin_once`` in a loop: rclpy 7.1.6's ``EventsExecutor.spin()`` was seen to hang
    (a node spun that way never took its first message)."""
    kind = kind or os.environ.get('KAMANBARE_EXECUTOR', '') or 'events'
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
    if kind == 'multi':
        from rclpy.executors import MultiThreadedExecutor
        return MultiThreadedExecutor(num_threads=2, context=context)
    raise ValueError(f'executor must be one of {EXECUTORS}, got {kind!r} (KAMANBARE_EXECUTOR)')


def spin_node(factory, args=None, name: str = 'node') -> int:
    """Create the node with ``factory()`` and spin it until shutdown; returns the exit code.

    rclpy installs SIGINT/SIGTERM handlers in ``init``. A signal that shuts the context down while
    a callback is publishing surfaces as RCLError/RuntimeError from ``spin``: a clean stop when the
    context is already down. A ValueError from the factory (bad parameters) is reported, exit 2.
    Signals after the first are ignored (:class:`ShutdownSignals`).
    """
    signals = ShutdownSignals().install()
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        signals.spinning = True
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RCLError, RuntimeError):
        # also when the signal's KeyboardInterrupt hit pybind11 converting a message (it then
        # raises "Unable to convert call argument") before rclpy's handler thread shut the context down
        if rclpy.ok() and not signals.signalled:
            raise
    except ValueError as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        return 2
    finally:
        signals.stopping()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
