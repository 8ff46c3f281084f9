"""Inputs checked at the edge of a node: rejections counted and reported, callback errors contained.

:class:`InputGuard` (no ROS) counts every rejected input per source (a topic or service) with the
last reason, and decides when to log: the first rejection of a source at once, later ones at most
once per ``log_period`` seconds (with the count since), so a flood of bad data costs a counter
increment, not a log line. A callback that raises is counted the same way (source ``callback
<name>``) and never ends the node.

:func:`guard_node` wires it into an rclpy node: every later ``create_subscription``,
``create_service`` and ``create_timer`` callback is wrapped (an exception is counted and logged; a
service then answers ``success: false`` with the reason where the response has those fields), and
the counts go out on /diagnostics as ``<node>: inputs`` (WARN while new rejections arrive, OK once
they stop; at most once per second, on the wall clock, so it works while sim time stands still).
The messages' fields are checked by each node (length, finiteness, ranges); this only counts,
reports and contains.

The DDS domain is trusted (kamanbare_mission PROTOCOL.md, threat model): these checks make the
nodes robust against stray and buggy publishers, they do not authenticate anybody.
"""

from __future__ import annotations

import time

MAX_NAMES = 64          # a JointState of this robot has 16 channels; more than this is oversized


class InputGuard:
    def __init__(self, name: str, log=None, clock=time.monotonic, log_period: float = 5.0):
        self.name = name
        self.log = log or (lambda text: None)
        self.clock = clock
        self.log_period = log_period
        self.counts: dict = {}
        self.last: dict = {}
        self._logged: dict = {}        # source -> (time of the last log line, count then)
        self.dirty = False
        self._reported: dict = {}

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def reject(self, source: str, reason: str) -> None:
        """One rejected input of ``source`` (e.g. 'topic battery') for ``reason`` (one line)."""
        n = self.counts.get(source, 0) + 1
        self.counts[source] = n
        self.last[source] = reason[:300]
        self.dirty = True
        now = self.clock()
        logged = self._logged.get(source)
        if logged is None or now - logged[0] >= self.log_period:
            since = n - (logged[1] if logged else 0)
            self._logged[source] = (now, n)
            more = f' ({since} since the last report, {n} in all)' if logged else ''
            self.log(f'{source}: rejected: {reason[:300]}{more}')

    def error(self, source: str, exc: BaseException) -> None:
        self.reject(f'callback {source}', f'{type(exc).__name__}: {exc}')

    def wrap(self, source: str, fn, kind: str = 'topic'):
        """``fn`` with its exceptions counted (kind 'service': the response answers the failure)."""
        if kind == 'service':
            def guarded_service(request, response):
                try:
                    return fn(request, response)
                except Exception as exc:  # noqa: BLE001 - a bad request must not end the node
                    self.error(source, exc)
                    if hasattr(response, 'success'):
                        response.success = False
                    if hasattr(response, 'message'):
                        response.message = f'rejected: {type(exc).__name__}: {exc}'[:300]
                    return response
            return guarded_service

        def guarded(*args):
            try:
                return fn(*args)
            except Exception as exc:  # noqa: BLE001 - one bad message must not end the node
                self.error(source, exc)
                return None
        if kind == 'topic':
            def guarded_message(msg):     # one parameter: rclpy then passes the message only
                return guarded(msg)
            return guarded_message
        return guarded

    def status(self):
        """(level 0 OK / 1 WARN, message, values) for /diagnostics; marks the counts reported."""
        new = {s: n - self._reported.get(s, 0) for s, n in self.counts.items() if n > self._reported.get(s, 0)}
        self._reported = dict(self.counts)
        self.dirty = False
        values = {f'rejected.{s}': str(n) for s, n in sorted(self.counts.items())}
        values.update({f'last.{s}': r for s, r in sorted(self.last.items())})
        values['rejected_total'] = str(self.total)
        if new:
            worst = max(new, key=new.get)
            return 1, (f'{sum(new.values())} input(s) rejected, e.g. {worst}: {self.last[worst]}')[:300], values
        return 0, f'inputs ok ({self.total} rejected in all)', values


def oversized(msg, limit: int = MAX_NAMES) -> str | None:
    """Why a JointState-like message is oversized (names or value arrays beyond ``limit``), or None."""
    for field in ('name', 'position', 'velocity', 'effort'):
        n = len(getattr(msg, field, ()))
        if n > limit:
            return f'{field} has {n} entries (at most {limit})'
    return None


def guard_node(node, publish_diagnostics: bool = True) -> InputGuard:
    """Wrap the node's later callbacks (see the module docstring) and report on /diagnostics."""
    logger = node.get_logger()
    guard = InputGuard(node.get_name(), log=lambda text: logger.warning(text))
    create_subscription, create_service, create_timer = node.create_subscription, node.create_service, \
        node.create_timer

    def subscription(msg_type, topic, callback, *args, **kwargs):
        return create_subscription(msg_type, topic, guard.wrap(f'topic {topic}', callback), *args, **kwargs)

    def service(srv_type, srv_name, callback, *args, **kwargs):
        return create_service(srv_type, srv_name, guard.wrap(f'service {srv_name}', callback, 'service'),
                              *args, **kwargs)

    def timer(period, callback, *args, **kwargs):
        name = getattr(callback, '__name__', 'timer')
        return create_timer(period, guard.wrap(f'timer {name}', callback, 'timer'), *args, **kwargs)

    node.create_subscription, node.create_service, node.create_timer = subscription, service, timer
    if publish_diagnostics:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from rclpy.clock import Clock, ClockType
        pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        levels = (DiagnosticStatus.OK, DiagnosticStatus.WARN)

        last = {'level': 0}

        def report():
            if not (guard.dirty or last['level']):      # new rejections, or the OK after a WARN
                return
            level, message, values = guard.status()
            last['level'] = level
            arr = DiagnosticArray()
            arr.header.stamp = node.get_clock().now().to_msg()
            arr.status = [DiagnosticStatus(level=levels[level], name=f'{node.get_name()}: inputs',
                                           hardware_id='kamanbare', message=message,
                                           values=[KeyValue(key=k, value=v) for k, v in values.items()])]
            pub.publish(arr)
        create_timer(1.0, guard.wrap('timer inputs report', report, 'timer'),
                     clock=Clock(clock_type=ClockType.STEADY_TIME))
    node.input_guard = guard
    return guard
