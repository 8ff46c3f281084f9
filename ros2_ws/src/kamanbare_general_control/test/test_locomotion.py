"""cmd_vel to CPG speed and per-leg hip gains."""

import math

import numpy as np
import pytest

from kamanbare_general_control.locomotion import LocomotionParams, command_to_gait

P = LocomotionParams(nominal_speed=0.05, track=0.3)


def test_nominal_forward():
    g = command_to_gait(0.05, 0.0, 1.0, P)
    assert not g.standing and g.time_scale == pytest.approx(1.0)
    np.testing.assert_allclose(g.hip_gain, 1.0)


def test_faster_splits_between_frequency_and_stride():
    g = command_to_gait(0.2, 0.0, 1.0, P)  # 4x nominal
    assert g.time_scale == pytest.approx(0.5)  # period halves
    np.testing.assert_allclose(g.hip_gain, 2.0)  # stride doubles
    capped = command_to_gait(5.0, 0.0, 1.0, P)
    assert capped.time_scale == pytest.approx(1 / math.sqrt(P.max_ratio))


def test_backwards_and_turning():
    back = command_to_gait(-0.05, 0.0, 1.0, P)
    np.testing.assert_allclose(back.hip_gain, -1.0)
    left = command_to_gait(0.05, 0.2, 1.0, P)  # turn left: right legs (LEG2, LEG4) stride longer
    assert left.hip_gain[1] > left.hip_gain[0] and left.hip_gain[3] > left.hip_gain[2]
    spin = command_to_gait(0.0, 0.5, 1.0, P)  # in place: left legs backwards, right legs forwards
    assert spin.hip_gain[0] < 0 < spin.hip_gain[1]


def test_zero_stands_and_bad_input_is_refused():
    assert command_to_gait(0.0, 0.0, 1.0, P).standing
    with pytest.raises(ValueError, match='finite'):
        command_to_gait(float('nan'), 0.0, 1.0, P)
