"""Small rclpy helpers shared by the three nodes: ranged parameters, REP 107 diagnostics, signals."""

from __future__ import annotations

import signal

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import uninstall_signal_handlers

LEVELS = {0: b'\x00', 1: b'\x01', 2: b'\x02', 3: b'\x03'}
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)


def declare(node, name: str, default, description: str, lo=None, hi=None, step=0):
    """Declare a read-only parameter whose type is the default's; numbers get an enforced [lo, hi] range.

    Read-only because the nodes read their parameters once at start: a later change would be
    silently ignored, so rclpy refuses it instead.
    """
    d = ParameterDescriptor(description=description, read_only=True)
    if isinstance(default, float) and lo is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=float(step))]
    elif isinstance(default, int) and not isinstance(default, bool) and lo is not None:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=int(step))]
    return node.declare_parameter(name, default, d).value


def status(name: str, level: int, message: str, values: dict, hardware_id: str = 'kamanbare') -> DiagnosticStatus:
    s = DiagnosticStatus()
    s.level = LEVELS[level]
    s.name = name
    s.message = message[:500]
    s.hardware_id = hardware_id
    s.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    return s


def array(node, statuses) -> DiagnosticArray:
    a = DiagnosticArray()
    a.header.stamp = node.get_clock().now().to_msg()
    a.status = list(statuses)
    return a


def level_of(s: DiagnosticStatus) -> int:
    lv = s.level
    if isinstance(lv, (bytes, bytearray)):
        return lv[0] if lv else 0
    return int(lv)


def seconds(node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def spin(node, executor=None, signals=None):
    """Spin until shutdown; a signal-triggered shutdown is a clean end, whatever it interrupted.

    rclpy 7.1.6's signal handler shuts the context down while the executor may be inside a wait or
    a callback: besides KeyboardInterrupt and ExternalShutdownException, that race surfaces as a
    RuntimeError ('the given context is not valid', 'Failed to publish: publisher's context is
    invalid', 'Unable to convert call argument'), seen here in about half of the SIGINTs sent to a
    busy node. Such an error after the context is down is the shutdown; before, a real failure.
    With ``signals`` (:class:`ShutdownSignals`), also after a signal: its KeyboardInterrupt can hit
    pybind11 converting a message (then a RuntimeError) before rclpy's handler thread shut the
    context down.
    """
    try:
        if executor is None:
            rclpy.spin(node)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - any error once the context is down is the shutdown race
        context = node.context
        if context.ok() and not (signals is not None and signals.signalled):
            raise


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
    process exits crashed it with SIGSEGV) and ignores both signals from then on. (The same class
    as kamanbare_general_control.node_main's; this package does not depend on that one.)
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, on_first=None):
        self.signalled = False
        self.spinning = False
        self.on_first = on_first      # called instead of raising KeyboardInterrupt (e.g. an asyncio stop)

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
        self.signalled = True
        try:
            uninstall_signal_handlers()
        except Exception:  # noqa: BLE001 - none installed (SignalHandlerOptions.NO) or already removed
            pass
        for s in self.SIGNALS:
            signal.signal(s, signal.SIG_IGN)


def run_node(factory, args=None) -> int:
    """rclpy.init, create the node with ``factory()``, :func:`spin` it, stop cleanly; exit code 0.

    Signals after the first are ignored (:class:`ShutdownSignals`)."""
    signals = ShutdownSignals().install()
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        # not spinning=True: rclpy.spin's wait has no timeout, and rclpy's handler may wake it
        # before the context is down; the KeyboardInterrupt then ends it (SingleThreadedExecutor)
        spin(node, signals=signals)
    except KeyboardInterrupt:       # a signal while the node was being created
        pass
    finally:
        signals.stopping()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
