"""The sensor frame's one writer and reader: values and stamps survive exactly, any channel order is
put back in CHANNELS order, and what is not a frame of the 16 channels is refused with the reason."""

import array

import numpy as np
import pytest

from kamanbare_description.names import CHANNELS
from kamanbare_general_control import sensor_frame as sf


def test_a_filled_frame_reads_back_bit_for_bit():
    rng = np.random.default_rng(3)
    pots, sw = rng.normal(0.0, 1.0, 16), rng.choice([-1.0, 0.0, 1.0], 16)
    msg = sf.fill_frame(sf.new_frame(), 12_345_000_000 + 5_000_000, pots, sw, tick=2470, control_period=0.005)
    assert list(msg.name) == list(CHANNELS) and (msg.tick, msg.control_period) == (2470, 0.005)
    assert isinstance(msg.position, array.array) and list(msg.switches) == [int(v) for v in sw]
    t_ns, p, s, why = sf.read_frame(msg)
    assert why is None and t_ns == 12_350_000_000
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 350_000_000)
    assert p.tobytes() == pots.tobytes() and s.tobytes() == sw.tobytes()
    # and through the wire: the typed message's serialization keeps every bit
    from rclpy.serialization import deserialize_message, serialize_message
    back = deserialize_message(serialize_message(msg), sf.FrameMsg)
    t2, p2, s2, _ = sf.read_frame(back)
    assert t2 == t_ns and p2.tobytes() == pots.tobytes() and s2.tobytes() == sw.tobytes()


def test_a_frame_from_another_publisher_in_another_order_is_reordered():
    order = list(reversed(CHANNELS))
    values = [float(i) for i in range(16)]
    msg = sf.FrameMsg(name=order, position=values, switches=[(i % 3) - 1 for i in range(16)])
    _, p, s, why = sf.read_frame(msg)
    assert why is None
    assert p.tolist() == [values[order.index(c)] for c in CHANNELS]
    assert s.tolist() == [float((order.index(c) % 3) - 1) for c in CHANNELS]


@pytest.mark.parametrize('fields, reason', [
    ({'name': list(CHANNELS[:15]), 'position': [0.0] * 15, 'switches': [0] * 15}, 'not the 16 channels'),
    ({'name': list(CHANNELS[:15]) + ['j99'], 'position': [0.0] * 16, 'switches': [0] * 16}, 'not the 16 channels'),
    ({'name': list(CHANNELS), 'position': [0.0] * 16}, 'not the 16 channels'),
    ({'name': ['x'] * 100, 'position': [0.0] * 100, 'switches': [0] * 100}, 'at most'),
    ({'name': list(CHANNELS), 'position': [0.0] * 16, 'switches': [0] * 100}, 'switches has 100'),
])
def test_what_is_not_a_frame_is_refused_with_the_reason(fields, reason):
    t_ns, p, s, why = sf.read_frame(sf.FrameMsg(**fields))
    assert t_ns is None and p is None and s is None
    assert reason in why


def test_doubles_keeps_every_bit():
    x = np.array([1e-310, -0.0, np.pi, 1e308, np.nan])
    d = sf.doubles(x)
    assert d.typecode == 'd' and d.tobytes() == x.tobytes()
    assert sf.doubles([1.0, 2.0]).tolist() == [1.0, 2.0]


def test_the_frame_imu_reaches_the_reader_or_none_without_one():
    from sensor_msgs.msg import Imu
    msg = sf.fill_frame(sf.new_frame(), 1_000_000_000, np.zeros(16), np.zeros(16))
    assert sf.frame_accel(msg) is None                      # the message default: no reading
    imu = Imu()
    imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = 4.9, 0.0, 8.5
    msg = sf.fill_frame(sf.new_frame(), 1_000_000_000, np.zeros(16), np.zeros(16), imu=imu)
    assert sf.frame_accel(msg).tolist() == [4.9, 0.0, 8.5]
    imu.linear_acceleration.x = float('nan')
    assert sf.frame_accel(sf.fill_frame(sf.new_frame(), 1, np.zeros(16), np.zeros(16), imu=imu)) is None
