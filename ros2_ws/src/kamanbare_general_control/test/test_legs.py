"""CPG outputs to joint references."""

import numpy as np
import pytest

from kamanbare_description.names import CHANNELS, CLAWS, HIPS, JOINTS, joint_name
from kamanbare_general_control.legs import LegMappingParams, joint_references, lift_profile, oscillator_phase


def one_cycle(n=4000, amp=0.3, period=2.0):
    t = np.linspace(0, period, n, endpoint=False)
    w = 2 * np.pi / period
    return amp * np.cos(w * t), -amp * w * np.sin(w * t), w


def test_names():
    assert len(CHANNELS) == 16 and len(JOINTS) == 12 and len(CLAWS) == 4
    assert CHANNELS[:4] == ('j11', 'j12', 'j13', 'claw1')
    assert HIPS == ('j11', 'j21', 'j31', 'j41')
    with pytest.raises(ValueError):
        joint_name(5, 1)


def test_phase_estimate_of_a_cosine():
    h, hdot, w = one_cycle()
    theta = oscillator_phase(h, hdot, w)
    np.testing.assert_allclose(np.unwrap(theta), np.linspace(0, 2 * np.pi, len(h), endpoint=False), atol=1e-9)


@pytest.mark.parametrize('duty', [0.5, 0.75, 0.8])
def test_duty_factor_is_the_stance_fraction(duty):
    h, hdot, w = one_cycle()
    s = lift_profile(oscillator_phase(h, hdot, w), duty)
    assert np.mean(s == 0.0) == pytest.approx(duty, abs=1e-3)
    # the swing is while the hip swings forward (dH/dt > 0)
    assert np.all(hdot[s > 0] > 0)


def test_references():
    h, hdot, w = one_cycle(n=400)
    p = LegMappingParams(hip_gain=0.5)
    for i in range(0, 400, 37):
        hk = np.array([h[i], h[(i + 100) % 400], h[(i + 200) % 400], h[(i + 300) % 400]])
        hd = np.array([hdot[i], hdot[(i + 100) % 400], hdot[(i + 200) % 400], hdot[(i + 300) % 400]])
        names, pos, s = joint_references(hk, hd, w, p)
        assert names == CHANNELS
        np.testing.assert_allclose(pos[0::4], 0.5 * hk)
        np.testing.assert_allclose(pos[1::4], p.j2_stance + p.j2_lift * s)
        assert np.all((pos[3::4] > 0) == (s > 0))  # claws open only in swing
        assert np.sum(s > 0) <= 1  # in the quarter-period walk at most one foot is in the air


def test_bad_mapping_rejected():
    with pytest.raises(ValueError, match='duty_factor'):
        LegMappingParams(duty_factor=0.3).validate()
