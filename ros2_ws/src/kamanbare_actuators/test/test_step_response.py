"""Step response of the tuned position loop on the sim's motor and robot model (no ROS).

The sim's ROS-free core (PyBullet + motor, gearbox, H-bridge, potentiometer models) stands on flat
ground; one joint gets a 0.3 rad step while the others hold. The figures are in the README.
"""

import pathlib

import numpy as np
import pytest

from kamanbare_actuators.boards import BoardParams, MotorBoards
from kamanbare_general_control.robot_names import CHANNELS
from kamanbare_sim import core as sim_core

URDF = pathlib.Path(__file__).resolve().parents[4] / 'urdf' / 'kamanbare.urdf'


def step_response(joint, amp=0.3, duration=1.0):
    sim = sim_core.SimCore(str(URDF), sim_core.SimParams())
    try:
        b = MotorBoards(sim.lower, sim.upper, BoardParams())
        i = CHANNELS.index(joint)
        dt = sim.p.control_dt
        hold = np.clip(np.zeros(16), sim.lower, sim.upper)
        t = 0.0
        for _ in range(100):  # settle on the stance posture
            b.set_references(CHANNELS, hold, t)
            sim.step(b.update(t, sim.potentiometers(), sim.switch_states()))
            t += dt
        start = sim.q[i]
        ref = hold.copy()
        ref[i] = start + amp
        trace = []
        for _ in range(int(duration / dt)):
            b.set_references(CHANNELS, ref, t)
            sim.step(b.update(t, sim.potentiometers(), sim.switch_states()))
            t += dt
            trace.append(sim.q[i])
        y = (np.array(trace) - start) / amp
        tt = np.arange(1, len(y) + 1) * dt
        rise = tt[np.argmax(y >= 0.9)] - tt[np.argmax(y >= 0.1)]
        return rise, max(0.0, y.max() - 1.0), abs(1.0 - y[-40:].mean())
    finally:
        sim.close()


@pytest.mark.parametrize('joint', ['j11', 'j12', 'j13', 'j41'])
def test_step_response(joint):
    rise, overshoot, error = step_response(joint)
    print(f'{joint}: rise time (10-90 %) {rise * 1000:.0f} ms, overshoot {overshoot * 100:.1f} %, '
          f'steady error {error * 100:.2f} %')
    assert rise < 0.15
    assert overshoot < 0.10
    assert error < 0.03
