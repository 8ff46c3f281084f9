"""SimCore (PyBullet + the models, no ROS): joints, switches, claws, worlds, determinism, bad input."""

import pathlib

import numpy as np
import pybullet as pb
import pytest

from kamanbare_sim import motor, worlds
from kamanbare_sim.claw import ClawParams, GripState
from kamanbare_sim.core import CHANNELS, SimCore, SimParams, parse_command

URDF = pathlib.Path(__file__).resolve().parents[4] / 'urdf' / 'kamanbare.urdf'
IDX = {n: i for i, n in enumerate(CHANNELS)}


def make(**kw):
    world = kw.pop('world', None)
    p = SimParams(**kw)
    if world is not None:
        p.world = world
    return SimCore(URDF, p)


def duty(**channels):
    d = np.zeros(len(CHANNELS))
    for k, v in channels.items():
        d[IDX[k]] = v
    return d


def run(core, d, seconds):
    for _ in range(int(round(seconds / core.p.control_dt))):
        core.step(d)


def test_joint_driven_by_constant_pwm_moves_and_stops_at_its_switch():
    core = make(pot_noise=0.0)
    try:
        i = IDX['j12']
        run(core, duty(j12=0.6), 0.05)
        assert core.w[i] > 0.5, 'positive duty lifts the foot: the joint angle rises'
        run(core, duty(j12=0.6), 1.0)
        assert core.q[i] == pytest.approx(core.upper[i], abs=0.02)
        assert core.switch_states()[i] == 1.0
        assert core.applied_duty[i] == 0.0, 'the closed switch cuts the drive into it'
        assert core.potentiometers()[i] == pytest.approx(core.upper[i], abs=0.02)
        run(core, duty(j12=-0.6), 0.1)
        assert core.switch_states()[i] == 0.0 and core.w[i] < 0, 'driving away from the switch works'
    finally:
        core.close()


def test_free_joint_reaches_the_motor_models_no_load_speed():
    core = make()
    try:
        pb.setGravity(0, 0, 0, physicsClientId=core.client)
        pb.resetBasePositionAndOrientation(core.robot, (0, 0, 2.0), (0, 0, 0, 1), physicsClientId=core.client)
        i = IDX['j21']
        run(core, duty(j21=0.4), 0.08)
        v = motor.hbridge_voltage(0.4, core.battery.voltage, motor.JOINT_MOTOR)
        assert core.w[i] == pytest.approx(float(motor.no_load_speed(v)), rel=0.1)
        assert core.motor_current[i] == pytest.approx(float(motor.current(v, core.w[i])), rel=1e-3)
    finally:
        core.close()


def test_claw_closing_on_nothing_closes_fully_and_trips_its_switch():
    core = make()
    try:
        c = IDX['claw3']
        run(core, duty(claw3=1.0), 0.1)
        assert core.q[c] > 0.5 and core.switch_states()[c] == 0.0
        run(core, duty(claw3=-1.0), 0.5)
        assert core.q[c] == pytest.approx(0.0, abs=0.02)
        assert core.switch_states()[c] == -1.0
        assert core.claws[2].state == GripState.FREE       # flat ground is not bark: no grip
    finally:
        core.close()


@pytest.mark.parametrize('name', ['wall', 'tree'])
def test_claws_on_bark_hold_the_robot(name):
    core = make(world=worlds.WorldParams(name=name))
    try:
        assert all(core.gripping())
        p0 = np.array(core.base_pos)
        run(core, duty(), 1.5)
        assert all(core.gripping())
        assert np.linalg.norm(np.array(core.base_pos) - p0) < 0.03
        assert all(core.switch_states()[i] == 0.0 for i in core.claw_idx), 'bark in the claw: switch open'
    finally:
        core.close()


def test_grip_slips_when_pulled_harder_than_its_hold_force():
    core = make(world=worlds.WorldParams(name='wall'), claw=ClawParams(hold_force=2.0))  # weight share ~6.4 N
    try:
        z0 = core.base_pos[2]
        run(core, duty(), 1.0)
        assert not any(core.gripping())
        assert any(ev == 'slip' for _, _, ev in core.grip_events)
        assert core.base_pos[2] < z0 - 0.1, 'no grip left: the robot falls'
    finally:
        core.close()


def test_opening_releases_and_closing_on_bark_grips_again():
    core = make(world=worlds.WorldParams(name='wall'))
    try:
        k = 0
        c = core.claw_idx[k]
        run(core, duty(claw1=1.0), 0.1)
        assert core.claws[k].state == GripState.FREE and core.grip_cid[k] is None
        run(core, duty(claw1=-1.0), 0.3)
        assert core.claws[k].state == GripState.GRIPPING, core.grip_events
        assert core.q[c] > core.p.switch_tolerance and core.switch_states()[c] == 0.0
    finally:
        core.close()


def test_same_inputs_give_the_same_trajectory():
    def trajectory():
        core = make(seed=7)
        out = []
        try:
            for k in range(150):
                d = duty(j11=np.sin(k / 20), j12=0.3 * np.cos(k / 15), j33=-0.4, claw2=0.5)
                core.step(d)
                out.append(np.concatenate([core.q, core.potentiometers(), core.base_pos]))
        finally:
            core.close()
        return np.array(out)
    a, b = trajectory(), trajectory()
    assert np.array_equal(a, b)
    assert np.ptp(a[:, IDX['j11']]) > 0.1      # it did move


def test_battery_drains_with_motor_current():
    core = make(battery_charge=0.5)
    try:
        v_idle = core.battery.voltage
        run(core, duty(j11=1.0, j21=1.0, j31=1.0, j41=1.0), 0.02)
        assert core.battery.current > 1.0 and core.battery.voltage < v_idle
    finally:
        core.close()


def test_parse_command_rejects_bad_pwm():
    names = list(CHANNELS)
    ok, err = parse_command(names[::-1], [0.5] * 16)
    assert err is None and ok.shape == (16,)
    assert parse_command(names, [0.0] * 15)[1].startswith('length mismatch')
    assert 'unknown' in parse_command(names[:-1] + ['j99'], [0.0] * 16)[1]
    assert 'missing' in parse_command(names[:-1], [0.0] * 15)[1]
    assert 'duplicate' in parse_command(names[:-1] + ['j11'], [0.0] * 16)[1]
    assert 'nan' in parse_command(names, [float('nan')] + [0.0] * 15)[1]
    assert 'outside' in parse_command(names, [0.0] * 15 + [1.01])[1]


def test_bad_world_and_missing_urdf_stop_the_start():
    with pytest.raises(ValueError, match='unknown world'):
        make(world=worlds.WorldParams(name='moon'))
    with pytest.raises(FileNotFoundError):
        SimCore('/nonexistent/kamanbare.urdf')
    with pytest.raises(ValueError, match='multiple'):
        make(physics_dt=0.002, control_dt=0.005)


@pytest.mark.parametrize('angle', [-30.0, 25.0, 90.0])
def test_slope_world_starts_on_the_slope(angle):
    core = make(world=worlds.WorldParams(name='slope', slope_angle=angle))
    try:
        feet = [pb.getClosestPoints(core.robot, core.world.surface, 0.005, linkIndexA=link,
                                    physicsClientId=core.client) for link in core.foot_link]
        assert all(feet), 'the four feet start on the slope'
        assert not pb.getClosestPoints(core.robot, core.world.ground, 0.01, physicsClientId=core.client)
        if abs(angle) < 45:
            run(core, duty(), 0.2)
            assert pb.getContactPoints(core.robot, core.world.surface, physicsClientId=core.client)
    finally:
        core.close()


def test_missing_bark_patches_are_seeded_and_have_the_asked_fraction():
    w = worlds.WorldParams(name='wall', missing_fraction=0.3, patch_seed=5)
    pts = [(0.0, y, z) for y in np.arange(-0.5, 0.5, 0.03) for z in np.arange(0.0, 1.0, 0.03)]
    a = [worlds.patch_missing(w, p) for p in pts]
    assert a == [worlds.patch_missing(w, p) for p in reversed(pts)][::-1]       # order does not matter
    assert 0.25 < np.mean(a) < 0.35
    assert a != [worlds.patch_missing(worlds.WorldParams(name='wall', missing_fraction=0.3, patch_seed=6), p)
                 for p in pts]
    assert not any(worlds.patch_missing(worlds.WorldParams(name='wall'), p) for p in pts)
    with pytest.raises(ValueError):
        worlds.validate(worlds.WorldParams(name='wall', missing_fraction=1.5))


def test_claw_closing_on_a_missing_patch_finds_no_support():
    core = make(world=worlds.WorldParams(name='wall', missing_fraction=1.0))
    try:
        k, c = 0, IDX['claw1']
        run(core, duty(claw1=1.0), 0.1)
        run(core, duty(claw1=-1.0), 0.4)
        assert core.claws[k].state == GripState.FREE
        assert core.switch_states()[c] == -1.0, 'no bark to close on: the claw closes fully, switch trips'
    finally:
        core.close()
