"""The one ``main()`` of the graph's nodes: rclpy init, spin, a clean stop on SIGINT/SIGTERM.

Exit codes: 0 after a clean stop (a signal, or the context shut down); 2 when the node cannot start
with its parameters or configuration, with one line on stderr, ``<node>: error: <what>`` (for a
parameter: ``<node>: error: parameter <name>: <reason>``), never a traceback. Any other error is a
bug and ends with its traceback.
"""

from __future__ import annotations

import os
import signal
import sys

START_ERRORS = (ValueError, FileNotFoundError)   # with rclpy's ParameterException (see start_errors)
EXECUTORS = ('events', 'single')


class StartError(ValueError):
    """The node cannot start with this configuration (the message says why, in one line)."""


class ShutdownSignals:
    """SIGINT/SIGTERM handling that survives a second signal during shutdown.

    A Ctrl-C in a terminal signals the whole process group, and ``ros2 launch`` forwards its own
    SIGINT as well, so a node often gets SIGINT twice. Install before ``rclpy.init`` (rclpy's
    handler, which shuts the context down and wakes the executor, then chains to this one). The
    first signal calls ``on_first`` if given (e.g. an asyncio stop), else raises KeyboardInterrupt,
    except once ``spinning`` is set: a loop of ``spin_once(timeout)`` that checks ``rclpy.ok()``
    ends by itself after rclpy's shutdown, and an exception raised inside a callback would be
    logged as a FATAL callback error by the EventsExecutor. Any later signal is ignored.
    :meth:`stopping` removes rclpy's handler (``try_shutdown`` leaves it installed, and a signal
    reaching it while the process exits crashed it with SIGSEGV) and ignores both signals from then on.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, on_first=None):
        self.signalled = False
        self.spinning = False
        self.on_first = on_first

    def install(self):
        for s in self.SIGNALS:
            signal.signal(s, self._on_signal)
        return self

    def _on_signal(self, signum, frame):
        if self.signalled:
            return
        self.signalled = True
        if self.on_first is not None:
            self.on_first()
            return
        if not self.spinning:
            raise KeyboardInterrupt

    def stopping(self):
        from rclpy.signals import uninstall_signal_handlers
        self.signalled = True
        try:
            uninstall_signal_handlers()
        except Exception:  # noqa: BLE001 - none installed (SignalHandlerOptions.NO) or already removed
            pass
        for s in self.SIGNALS:
            signal.signal(s, signal.SIG_IGN)


def make_executor(kind: str | None = None, context=None):
    """The experimental EventsExecutor ('events', the default: about 40 % less CPU per tick than
    the SingleThreadedExecutor in the lockstep loop, measured) or rclpy's SingleThreadedExecutor
    ('single'); default: $KAMANBARE_EXECUTOR, else 'events'. ValueError for another name.

    No MultiThreadedExecutor: its ``spin_once`` hands the callback to a pool thread and returns, so
    the sim's tick (run by the loop between ``spin_once`` calls) races the callbacks it must follow;
    composed that way the lockstep loop once stopped (3 s of sim time not reached in 300 s in CI),
    and where it ran it was about 12x slower than the EventsExecutor (one Python process gains
    nothing from a second thread).

    Spin it with ``spin_once`` in a loop: rclpy 7.1.6's ``EventsExecutor.spin()`` was seen to hang
    (a node spun that way never took its first message)."""
    kind = kind or os.environ.get('KAMANBARE_EXECUTOR', '') or 'events'
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
    raise ValueError(f'executor must be one of {EXECUTORS}, got {kind!r} (KAMANBARE_EXECUTOR)')


def start_errors(extra=()) -> tuple:
    """The exceptions that mean a bad start (parameters, configuration), not a bug."""
    from rclpy.exceptions import ParameterException
    return (*START_ERRORS, StartError, ParameterException, *extra)


def error_line(name: str, exc: BaseException) -> str:
    """``<name>: error: <message>`` on one line."""
    text = ' '.join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, FileNotFoundError) and exc.filename and str(exc.filename) not in text:
        text = f'{text}: {exc.filename}'
    return f'{name}: error: {text}'


def report_bad_start(name: str, exc: BaseException) -> int:
    """Print the one line of a bad start on stderr; returns 2 (the exit code)."""
    print(error_line(name, exc), file=sys.stderr, flush=True)
    return 2


def shutdown_race(context, signals: ShutdownSignals | None) -> bool:
    """Whether an error raised while spinning is the shutdown, not a failure.

    rclpy 7.1.6's signal handler shuts the context down while the executor may be inside a wait or
    a callback: besides KeyboardInterrupt and ExternalShutdownException, that race surfaces as a
    RuntimeError ('the given context is not valid', 'Failed to publish: publisher's context is
    invalid', 'Unable to convert call argument'). Such an error after the context is down, or after
    a signal (its KeyboardInterrupt can hit pybind11 converting a message before rclpy's handler
    thread shut the context down), is the shutdown; before, a real failure."""
    return not context.ok() or (signals is not None and signals.signalled)


def spin(node, executor=None, signals: ShutdownSignals | None = None):
    """Spin ``node`` (with ``executor``, else rclpy.spin) until shutdown; a signal-triggered
    shutdown is a clean end, whatever it interrupted (:func:`shutdown_race`). For a thread of its
    own beside an asyncio loop."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    try:
        if executor is None:
            rclpy.spin(node)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - any error once the context is down is the shutdown race
        if not shutdown_race(node.context, signals):
            raise


def run_node(factory, args=None, name: str = 'node', *, executor: str | None = None, loop=None,
             errors=(), on_signal=None) -> int:
    """Create the node with ``factory()``, spin it until shutdown; returns the exit code.

    ``executor``: 'events', 'single' or None ($KAMANBARE_EXECUTOR, else events). ``loop``, if given,
    is called as ``loop(node, executor, signals)`` instead of the default ``spin_once(0.1)`` loop and
    must return once ``rclpy.ok()`` is false. A start error (:func:`start_errors`, plus ``errors``)
    from ``factory`` is reported on one line, exit 2. Signals after the first are ignored
    (:class:`ShutdownSignals`).

    ``on_signal``, if given, is all the first SIGINT/SIGTERM does: rclpy is initialised without its
    signal handlers, so the context stays up and nothing is interrupted (a writer in the middle of a
    chunk, say); ``loop`` must then return once ``on_signal`` was called.
    """
    if on_signal is not None and loop is None:
        raise TypeError('run_node: on_signal needs a loop that returns once it was called')
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    signals = ShutdownSignals(on_first=on_signal).install()
    if on_signal is None:
        rclpy.init(args=args)
    else:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = factory()
        except start_errors(errors) as exc:
            return report_bad_start(name, exc)
        ex = make_executor(executor)
        ex.add_node(node)
        signals.spinning = True
        if loop is not None:
            loop(node, ex, signals)
        else:
            while rclpy.ok():
                ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - the shutdown race (see shutdown_race); otherwise re-raised
        if not shutdown_race(rclpy.get_default_context(), signals):
            raise
    finally:
        signals.stopping()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
