"""The graph's QoS profiles (REP 2003).

* sensor data (``SENSOR_DATA``, :func:`sensor_data`): best effort, volatile, keep last, as
  rclpy's ``qos_profile_sensor_data`` (depth 5 unless given);
* :func:`reliable`: reliable, volatile, keep last ``depth`` (commands, the lockstep chain, whatever a
  recorder must not lose);
* latched (``LATCHED``, :func:`latched`): reliable and transient local, so a late subscriber gets the
  last message (``robot_description``, ``mission/status``, ``/tf_static``); subscribers must ask for
  transient local too;
* :func:`latest`: best effort, depth 1 (a subscription only read for its newest message).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

SENSOR_DATA = qos_profile_sensor_data


def sensor_data(depth: int = 5) -> QoSProfile:
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def reliable(depth: int = 10, keep_all: bool = False) -> QoSProfile:
    """Reliable, volatile; ``keep_all``: a reader that must not lose a message to a flood from another
    publisher (the lockstep chain's inputs; ``depth`` then only sizes the initial allocation)."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def latched(depth: int = 1) -> QoSProfile:
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def latest() -> QoSProfile:
    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)


LATCHED = latched()
