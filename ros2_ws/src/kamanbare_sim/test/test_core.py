"""SimCore (PyBullet + the models, no ROS): joints, switches, claws, worlds, determinism, bad input."""

import dataclasses

import numpy as np
import pybullet as pb
import pytest

from kamanbare_actuators.boards import BoardParams, MotorBoards
from kamanbare_description import model, urdf_path
from kamanbare_sim import motor, worlds
from kamanbare_sim.claw import ClawParams, GripState
from kamanbare_sim.core import CHANNELS, SimCore, SimParams, parse_command

URDF = urdf_path()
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
        # at the end of its course: whenever its switch is closed, the drive into it is cut (the braked
        # motor then lets the lifted leg sink off the switch, and the drive resumes)
        cut = 0
        for _ in range(40):
            closed = core.switch_states()[i] == 1.0
            core.step(duty(j12=0.6))
            if closed:
                assert core.applied_duty[i] == 0.0, 'the closed switch cuts the drive into it'
                cut += 1
        assert cut > 0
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


class Holder:
    """The robot's motor boards holding joint references (the start pose unless told otherwise)."""

    def __init__(self, core):
        self.core, self.t = core, 0.0
        self.boards = MotorBoards(core.lower, core.upper, BoardParams())
        self.ref = core.q.copy()
        self.ref[3::4] = 0.0                       # claws: commanded closed

    def run(self, seconds, each=None):
        core = self.core
        for _ in range(int(round(seconds / core.p.control_dt))):
            if each is not None:
                each()
            self.boards.set_references(CHANNELS, self.ref, self.t)
            core.step(self.boards.update(self.t, core.potentiometers(), core.switch_states()))
            self.t += core.p.control_dt


def slips(core):
    return [ch for _, ch, ev in core.grip_events if ev == 'slip']


@pytest.mark.parametrize('world', [worlds.WorldParams(name='wall'), worlds.WorldParams(name='tree'),
                                   worlds.WorldParams(name='tree', tree_radius=1.0),
                                   worlds.WorldParams(name='slope', slope_angle=45.0, slope_bark=True)])
def test_claws_on_bark_hold_the_robot(world):
    core = make(world=world)
    try:
        assert all(core.gripping())
        p0 = np.array(core.base_pos)
        Holder(core).run(1.5)
        assert all(core.gripping()) and slips(core) == []
        assert np.linalg.norm(np.array(core.base_pos) - p0) < 0.01
        assert all(core.switch_states()[i] == 0.0 for i in core.claw_idx), 'bark in the claw: switch open'
    finally:
        core.close()


def test_grips_are_where_the_claw_tips_touch_the_bark():
    core = make(world=worlds.WorldParams(name='wall'))     # the wall's face is the plane x = 0
    try:
        for k in range(4):
            assert core.anchor[k][0] == pytest.approx(0.0, abs=core.p.claw.reach + 1e-4), 'no air gap'
            pad = pb.getClosestPoints(core.robot, core.world.surface, 0.01, linkIndexA=core.foot_link[k],
                                      physicsClientId=core.client)
            assert pad and min(pt[8] for pt in pad) < 0.001, 'the foot pad rests on the bark'
    finally:
        core.close()


def test_without_grips_the_robot_falls_off_the_wall():
    core = make(world=worlds.WorldParams(name='wall'), start_gripped=False)
    try:
        z0 = core.base_pos[2]
        h = Holder(core)
        h.ref[3::4] = core.q[3::4]                 # the claws stay open: nothing holds but friction
        h.run(1.0)
        assert not any(core.gripping())
        assert core.base_pos[2] < z0 - 0.3, 'nothing holds it: it falls to the ground'
    finally:
        core.close()


@pytest.mark.parametrize('leg', [0, 1, 2, 3])
def test_three_claws_at_the_default_limits_hold_the_robot_on_a_wall(leg):
    """One claw opens and its foot lifts off (a swing): the other three, at the documented limits, hold."""
    core = make(world=worlds.WorldParams(name='wall'))
    assert (core.p.claw.shear_force, core.p.claw.pull_force) == (ClawParams().shear_force, ClawParams().pull_force)
    try:
        h = Holder(core)
        p0 = np.array(core.base_pos)
        h.ref[4 * leg + 3] = 0.8
        h.run(0.2)
        lift = h.ref[4 * leg + 1] + 0.3 * np.minimum(1.0, np.arange(1, 61) / 60)   # lift the foot off in 0.3 s

        def swing():
            h.ref[4 * leg + 1] = lift[min(int(round(h.t / core.p.control_dt)) - 40, 59)]
        h.run(2.0, swing)
        assert [g for k, g in enumerate(core.gripping()) if k != leg] == [True] * 3
        assert not core.gripping()[leg] and slips(core) == []
        assert np.linalg.norm(np.array(core.base_pos) - p0) < 0.02
        assert max(core.peak_ratio[k] for k in range(4) if k != leg) < 1.0
    finally:
        core.close()


@pytest.mark.parametrize('direction', ['pull', 'shear'])
def test_a_claw_pulled_beyond_its_limit_slips(direction):
    """A growing force on one foot, off the bark (pull) or along it (shear): the claw lets go near its limit,
    the pull-off limit being the lower one."""
    core = make(world=worlds.WorldParams(name='wall'), physics_dt=0.001, control_dt=0.001)
    try:
        k = 0
        limit = core.p.claw.pull_force if direction == 'pull' else core.p.claw.shear_force
        unit = np.array([1.0, 0.0, 0.0]) if direction == 'pull' else np.array([0.0, 1.0, 0.0])
        applied = {'f': 0.0, 'at_slip': None}

        def push():
            if core.gripping()[k]:
                applied['f'] += 0.1                # 100 N/s
                tip = core.anchor[k]
                pb.applyExternalForce(core.robot, core.foot_link[k], (applied['f'] * unit).tolist(), tip.tolist(),
                                      pb.WORLD_FRAME, physicsClientId=core.client)
            elif applied['at_slip'] is None:
                applied['at_slip'] = applied['f']

        Holder(core).run(2.5 * limit / 100.0, push)
        assert slips(core)[:1] == ['claw1'], core.grip_events
        # it held while the force was well below its limit and let go near it (the other loads on the
        # claw - its share of the robot's weight - are up to about 15 N)
        assert 0.5 * limit < applied['at_slip'] < 1.5 * limit
    finally:
        core.close()


def test_a_claw_not_touching_the_bark_cannot_grip():
    core = make(world=worlds.WorldParams(name='wall'))
    try:
        h = Holder(core)
        k, c = 0, core.claw_idx[0]
        h.ref[c] = 0.8
        h.run(0.2)
        h.ref[c - 2] += 0.04                       # the foot a few mm off the bark
        h.run(0.5)
        tip = pb.getClosestPoints(core.robot, core.world.surface, 0.05, linkIndexA=core.claw_link[k],
                                  physicsClientId=core.client)
        gap = min(pt[8] for pt in tip)
        assert 0.001 < gap < 0.015, gap            # near, but not touching
        h.ref[c] = 0.0
        h.run(0.4)
        assert core.claws[k].state == GripState.FREE
        assert core.switch_states()[c] == -1.0, 'no bark in the claw: it closes fully, switch trips'
        assert all(core.gripping()[1:])
    finally:
        core.close()


def test_grips_weaker_than_the_robot_slip_and_it_falls():
    # a claw's share of the weight is about 6.4 N in shear, the upper claws' pull-off about 7 N
    core = make(world=worlds.WorldParams(name='wall'), claw=ClawParams(shear_force=3.0, pull_force=2.0))
    try:
        z0 = core.base_pos[2]
        Holder(core).run(1.0)
        assert not any(core.gripping())
        assert len(slips(core)) == 4
        assert core.base_pos[2] < z0 - 0.1, 'no grip left: the robot falls'
    finally:
        core.close()


def test_opening_releases_and_closing_on_bark_grips_again():
    core = make(world=worlds.WorldParams(name='wall'))
    try:
        h = Holder(core)
        k = 0
        c = core.claw_idx[k]
        h.ref[c] = 0.8
        h.run(0.2)
        assert core.claws[k].state == GripState.FREE and core.grip_cid[k] is None
        # the opening tip pushed the foot off the bark: press it back on (as a touchdown does), then close
        h.ref[c - 2] -= 0.03
        h.run(0.2)
        h.ref[c] = 0.0
        h.run(0.3)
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
    core = make(world=worlds.WorldParams(name='wall'))
    try:
        h = Holder(core)
        k, c = 0, IDX['claw1']
        h.ref[c] = 0.8
        h.run(0.2)
        # from now on the bark under every foot is missing: closing there catches nothing
        core.p.world = dataclasses.replace(core.p.world, missing_fraction=1.0)
        h.ref[c] = 0.0
        h.run(0.4)
        assert core.claws[k].state == GripState.FREE
        assert core.switch_states()[c] == -1.0, 'no bark to close on: the claw closes fully, switch trips'
        assert all(core.gripping()[1:])
    finally:
        core.close()


def test_the_start_grips_are_in_bark_even_where_patches_are_missing():
    core = make(world=worlds.WorldParams(name='wall', missing_fraction=1.0))
    try:
        assert all(core.gripping()), 'the robot is placed with its claws in bark'
    finally:
        core.close()


def front_gap(core) -> float:
    """Horizontal gap from the body's front face to the surface it faces (start on the ground)."""
    x, y = core.base_pos[0], core.base_pos[1]
    w = core.p.world
    if w.name == 'tree':
        return float(np.hypot(x, y) - w.tree_radius - worlds.BODY_FRONT)
    if w.name == 'wall':
        return float(x - worlds.BODY_FRONT)
    return float(-x - worlds.BODY_FRONT)   # slope: its foot is the line x = 0


@pytest.mark.parametrize('world', [worlds.WorldParams(name='wall', start_on_ground=True, start_distance=0.1),
                                   worlds.WorldParams(name='tree', start_on_ground=True, start_distance=0.25,
                                                      tree_radius=0.15),
                                   worlds.WorldParams(name='slope', slope_angle=45.0, slope_bark=True,
                                                      start_on_ground=True, start_distance=0.05)])
def test_start_on_the_ground_in_front_of_the_surface(world):
    core = make(world=world)
    try:
        assert not any(core.gripping()), 'claws start free'
        Holder(core).run(1.5)
        assert not any(core.gripping())
        assert core.base_pos[2] == pytest.approx(model.standing_height(), abs=0.01), 'standing, not fallen'
        up = np.array(core.rot_matrix()).reshape(3, 3)[:, 2]
        assert up[2] > np.cos(0.05), 'level'
        fwd = np.array(core.rot_matrix()).reshape(3, 3)[:, 0]
        assert front_gap(core) == pytest.approx(world.start_distance, abs=0.005)
        toward = -1.0 if world.name != 'slope' else 1.0
        assert fwd[0] * toward > 0.99, 'facing the surface'
        for pad, tip in zip(core.foot_link, core.claw_link):   # on its feet: claw tips or pads on the ground
            assert any(pb.getContactPoints(core.robot, core.world.ground, linkIndexA=link, physicsClientId=core.client)
                       for link in (pad, tip))
        for body in core.world.grippable:
            assert not pb.getClosestPoints(core.robot, body, 0.01, physicsClientId=core.client), 'clear of it'
    finally:
        core.close()


def test_start_on_the_ground_rejects_a_falling_slope_and_bad_distances():
    with pytest.raises(ValueError, match='rise'):
        make(world=worlds.WorldParams(name='slope', slope_angle=-20.0, start_on_ground=True))
    with pytest.raises(ValueError, match='start_distance'):
        make(world=worlds.WorldParams(name='wall', start_on_ground=True, start_distance=-0.1))
