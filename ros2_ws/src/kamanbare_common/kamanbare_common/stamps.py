"""Stamps: sim time in seconds to and from builtin_interfaces/Time, and a node's clock."""

from __future__ import annotations

import math


def to_msg(t: float):
    """builtin_interfaces/Time of ``t`` seconds (rounded to the nanosecond); ValueError if negative or not finite."""
    from builtin_interfaces.msg import Time
    if not math.isfinite(t) or t < 0:
        raise ValueError(f'a stamp must be a finite time >= 0 s, got {t!r}')
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def to_ns(stamp) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_sec(stamp) -> float:
    """Seconds of a builtin_interfaces/Time."""
    return stamp.sec + stamp.nanosec * 1e-9


def now_sec(node) -> float:
    """The node's clock now in seconds (sim time when ``use_sim_time``)."""
    return node.get_clock().now().nanoseconds * 1e-9
