"""The sensor frame of one control tick (``hardware/frame``): its message type, and the one place
that writes and reads it.

The sim publishes one frame per control tick; general_control and actuators_control tick on it
(docs/interfaces.md, "The sensor frame"). Every publisher and subscriber of the frame takes the
type from here (``FrameMsg``) and goes through :func:`new_frame`, :func:`fill_frame` and
:func:`read_frame`, so the wire type is one import: ``kamanbare_interfaces/SensorFrame`` (``name`` = the 16 channels in
``CHANNELS`` order, ``position`` = potentiometer readings [rad], ``switches`` = end-switch states
``SwitchStates`` LOWER -1 / OPEN 0 / UPPER +1, ``tick`` and ``control_period``, ``imu`` = the
body IMU of the tick, ``battery`` = the last battery reading; ``velocity`` and ``effort`` empty:
the potentiometers measure neither; ``claws`` empty: the sim's grip states are ground truth,
which no controller reads, and the claw angles are in ``position``).

:func:`read_frame` checks the structure (size, the 16 channels, one value each) and puts the
values in ``CHANNELS`` order; the nodes check the values' meaning (finite, plausible) themselves.
"""

from __future__ import annotations

import array

from builtin_interfaces.msg import Time as TimeMsg
import numpy as np

from kamanbare_description.names import CHANNELS
from kamanbare_interfaces.msg import SensorFrame as FrameMsg

from .input_guard import oversized

TOPIC = 'hardware/frame'
N = len(CHANNELS)
_ORDER_CACHE: dict = {}

__all__ = ['FrameMsg', 'TOPIC', 'channel_order', 'fill_frame', 'frame_accel', 'new_frame', 'read_frame', 'stamp_ns',
           'doubles']


def doubles(values) -> array.array:
    """A float64 field value (array.array 'd') from a numpy array or a sequence of floats: rclpy's
    generated setters take it as is, without checking every element in Python."""
    if isinstance(values, np.ndarray):
        out = array.array('d')
        out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
        return out
    return array.array('d', values)


def channel_order(names):
    """Indices that put a 16-channel message's values in ``CHANNELS`` order (cached per name list),
    or None when the names are not exactly the 16 channels."""
    if len(names) != N:
        return None
    key = tuple(names)
    idx = _ORDER_CACHE.get(key)
    if idx is None:
        if sorted(key) != sorted(CHANNELS):
            return None
        if len(_ORDER_CACHE) >= 64:       # orders seen are few; a flood of permutations must not grow it
            _ORDER_CACHE.clear()
        idx = _ORDER_CACHE[key] = np.array([key.index(c) for c in CHANNELS])
    return idx


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def new_frame() -> FrameMsg:
    """A frame message to fill at every tick (the channel names set once)."""
    return FrameMsg(name=list(CHANNELS))


def fill_frame(msg: FrameMsg, t_ns: int, potentiometers, switches, tick: int = 0,
               control_period: float = 0.0, imu=None, battery=None) -> FrameMsg:
    """Write tick ``t_ns`` (index ``tick``)'s readings (``CHANNELS`` order; switches -1/0/+1) into
    ``msg`` (from :func:`new_frame`); ``imu`` and ``battery`` messages when given."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    # new field objects, never changed in place: a reader in the same process may keep them
    msg.header.stamp = TimeMsg(sec=sec, nanosec=nanosec)
    msg.tick = int(tick)
    msg.control_period = float(control_period)
    msg.position = doubles(potentiometers)
    sw = array.array('b')
    sw.frombytes(np.clip(np.rint(np.asarray(switches, dtype=np.float64)), -1, 1).astype(np.int8).tobytes())
    msg.switches = sw
    if imu is not None:
        msg.imu = imu
    if battery is not None:
        msg.battery = battery
    return msg


def read_frame(msg):
    """``(t_ns, potentiometers, switches, None)`` in ``CHANNELS`` order (numpy arrays), or
    ``(None, None, None, reason)`` for a message that is not a frame of the 16 channels."""
    why = oversized(msg) or (f'switches has {len(msg.switches)} entries' if len(msg.switches) > 64 else None)
    if why:
        return None, None, None, why
    idx = channel_order(msg.name)
    if idx is None or len(msg.position) != N or len(msg.switches) != N:
        return None, None, None, 'not the 16 channels with position and switches'
    pos = np.frombuffer(msg.position, dtype=np.float64) if isinstance(msg.position, array.array) \
        else np.asarray(msg.position, dtype=np.float64)
    sw = np.asarray(msg.switches, dtype=np.float64)
    return stamp_ns(msg), pos[idx], sw[idx], None


def frame_accel(msg):
    """The frame's imu specific force (``imu.linear_acceleration``, imu_link = base_link axes) [m/s^2] as a
    numpy array, or None when the frame carries no imu reading (all zero, the message default) or one
    that is not finite."""
    la = msg.imu.linear_acceleration
    a = np.array([la.x, la.y, la.z], dtype=np.float64)
    if not np.all(np.isfinite(a)) or not np.any(a):
        return None
    return a
