"""Step response of the tuned position loop on the sim's motor and robot model (no ROS).

The sim's ROS-free core (PyBullet + motor, gearbox, H-bridge, potentiometer models) stands on flat
ground; one joint gets a 0.3 rad step while the others hold (``kamanbare_evaluation.offline``, which
also draws the README's figure). The figures are in the README.
"""

import pytest

from kamanbare_evaluation.offline import step_response


@pytest.mark.parametrize('joint', ['j11', 'j12', 'j13', 'j41'])
def test_step_response(joint):
    _, _, f = step_response(joint)
    print(f'{joint}: rise time (10-90 %) {f["rise_time_s"] * 1000:.0f} ms, overshoot {f["overshoot"] * 100:.1f} %, '
          f'steady error {f["steady_error"] * 100:.2f} %')
    assert f['rise_time_s'] < 0.15
    assert f['overshoot'] < 0.10
    assert f['steady_error'] < 0.03
