"""REP 107 diagnostics: levels, one DiagnosticStatus, the DiagnosticArray for /diagnostics."""

from __future__ import annotations

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}
MESSAGE_MAX = 500          # characters of a status message


def level_byte(level) -> bytes:
    """DiagnosticStatus.level as rclpy wants it (a byte) from 0..3 or a byte."""
    if isinstance(level, (bytes, bytearray)):
        return bytes(level[:1]) or b'\x00'
    level = int(level)
    if level not in LEVEL_NAMES:
        raise ValueError(f'diagnostic level must be 0 (OK), 1 (WARN), 2 (ERROR) or 3 (STALE), got {level}')
    return bytes((level,))


def level_of(s) -> int:
    """The level of a DiagnosticStatus (or a level byte) as an int 0..3."""
    lv = getattr(s, 'level', s)
    if isinstance(lv, (bytes, bytearray)):
        return lv[0] if lv else 0
    return int(lv)


def key_values(values) -> list:
    """KeyValue list from a dict (or pairs); values become strings."""
    from diagnostic_msgs.msg import KeyValue
    items = values.items() if hasattr(values, 'items') else values
    return [KeyValue(key=str(k), value=str(v)) for k, v in items]


def status(name: str, level, message: str, values=None, hardware_id: str = 'kamanbare'):
    """One DiagnosticStatus: ``name`` (by convention '<node>: <part>'), level 0..3, message, key/values."""
    from diagnostic_msgs.msg import DiagnosticStatus
    s = DiagnosticStatus()
    s.level = level_byte(level)
    s.name = name
    s.message = str(message)[:MESSAGE_MAX]
    s.hardware_id = hardware_id
    s.values = key_values(values or {})
    return s


def array(stamp, statuses):
    """A DiagnosticArray of ``statuses`` stamped ``stamp`` (a builtin_interfaces Time, or a node: its clock's now)."""
    from diagnostic_msgs.msg import DiagnosticArray
    a = DiagnosticArray()
    if hasattr(stamp, 'get_clock'):
        stamp = stamp.get_clock().now().to_msg()
    a.header.stamp = stamp
    a.status = list(statuses)
    return a
