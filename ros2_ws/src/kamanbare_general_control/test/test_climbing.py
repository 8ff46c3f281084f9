"""Foot path, rigid stance motion, claw coordination and gait timing, without the sim."""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from kamanbare_description.kinematics import LegGeometry
from kamanbare_general_control.climbing import (
    SEARCH_PATTERN,
    ClawCoordinator,
    ClawParams,
    FootPathParams,
    FootTracker,
    LegState,
    body_to_hip,
    command_twist,
    foot_path,
    hip_to_body,
    leg_phases,
    move_body,
    move_world_point,
)
from kamanbare_general_control.controller import ControllerParams, GeneralController
from kamanbare_general_control.network import PRESETS

P = FootPathParams()
G = LegGeometry()
START = np.array([[0.01, 0.14, -0.12], [-0.02, 0.135, -0.118], [0.0, 0.14, -0.12], [0.015, 0.142, -0.121]])


def pairwise(points):
    p = np.asarray(points)
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)


def test_foot_path_shape():
    theta = np.linspace(0, 1, 1001, endpoint=False)
    x, y, z = foot_path(theta, 0.05, P)
    stance = theta < P.duty_factor
    assert x[0] == pytest.approx(0.025) and x[stance][-1] == pytest.approx(-0.025, abs=1e-4)
    assert np.all(np.diff(x[stance]) < 0)           # stance sweeps back at constant speed
    assert np.allclose(np.diff(x[stance]), np.diff(x[stance])[0])
    assert np.all(z[stance] == -P.depth) and z[~stance].max() == pytest.approx(-P.depth + P.lift, abs=1e-4)


def test_hip_and_body_frames_round_trip():
    body = hip_to_body(START, G)
    assert body[0, 0] == pytest.approx(0.11 + 0.01) and body[0, 1] == pytest.approx(0.08 + 0.14)
    assert body[3, 1] == pytest.approx(-(0.08 + 0.142))                 # right legs: outward is -y
    np.testing.assert_allclose(body_to_hip(body, G), START)


@given(v=st.tuples(*[st.floats(-0.2, 0.2)] * 3), w=st.tuples(*[st.floats(-1.0, 1.0)] * 3), s=st.floats(0.0, 3.0))
@settings(max_examples=60, deadline=None)
def test_screw_motion_is_rigid_and_inverts(v, w, s):
    pts = hip_to_body(START, G)
    moved = move_body(pts, v, w, s)
    np.testing.assert_allclose(pairwise(moved), pairwise(pts), atol=1e-9)
    # a world-fixed point seen from the moved body, carried back with the body, is where it was
    np.testing.assert_allclose(move_body(move_world_point(pts, v, w, s), v, w, s), pts, atol=1e-9)


def test_wall_twist_turns_about_the_normal_and_trunk_twist_circles_the_axis():
    v, w = command_twist(0.05, 0.3, P, G)
    assert np.allclose(w, [0, 0, 0.3]) and np.allclose(v, [0.05, 0, 0])
    trunk = FootPathParams(surface_radius=0.25)
    v, w = command_twist(0.0, 0.3, trunk, G)
    axis_depth = 0.25 + trunk.hug + G.foot_radius
    assert np.allclose(w, [-0.3, 0, 0]) and v[1] == pytest.approx(0.3 * axis_depth)   # to the robot's left
    feet = hip_to_body(START, G)
    moved = move_world_point(feet, v, w, 1.0)
    # stance feet stay on their circles about the trunk axis (the body goes around the trunk)
    r0 = np.hypot(feet[:, 1], feet[:, 2] + axis_depth)
    r1 = np.hypot(moved[:, 1], moved[:, 2] + axis_depth)
    np.testing.assert_allclose(r1, r0, atol=1e-9)
    assert np.all(moved[:, 1] < feet[:, 1])            # feet move right in the body frame: the body went left


@pytest.mark.parametrize('cmd', [(0.05, 0.0), (0.05, 0.3), (-0.05, -0.3), (0.0, 0.3)])
@pytest.mark.parametrize('radius', [0.0, 0.25])
def test_stance_feet_move_as_one_rigid_body(cmd, radius):
    p = FootPathParams(surface_radius=radius)
    tr = FootTracker(p)
    tr.capture(START)
    v, w = command_twist(*cmd, p, G)
    before = hip_to_body(tr.feet, G)
    for _ in range(60):     # 0.3 s: every foot stays within its leg's reach
        tr.update(np.zeros(4), np.zeros(4, bool), v, w, 0.005, 1.6)
    assert not tr.range_limited
    after = hip_to_body(tr.feet, G)
    np.testing.assert_allclose(pairwise(after), pairwise(before), atol=1e-9)   # nothing strains the grips
    np.testing.assert_allclose(after, move_world_point(before, v, w, 0.3), atol=1e-9)


def test_a_stance_foot_at_the_end_of_its_reach_holds_the_body():
    p = FootPathParams()
    tr = FootTracker(p)
    tr.capture(START)
    v, w = command_twist(0.05, 0.0, p, G)
    for _ in range(2000):   # 10 s of stance: far more than any stride
        tr.update(np.zeros(4), np.zeros(4, bool), v, w, 0.005, 1.6)
    assert tr.range_limited
    # every foot is still reachable with its joints inside their ranges, and the motion was rigid
    assert all(tr.reachable(k, tr.feet[k]) for k in range(4))
    np.testing.assert_allclose(pairwise(hip_to_body(tr.feet, G)), pairwise(hip_to_body(START, G)), atol=1e-9)


def test_swing_lands_on_the_neutral_point_carried_half_a_stance_ahead():
    tr = FootTracker(FootPathParams(hug=0.0))     # neutral points where the feet started
    tr.capture(START)
    v, w = command_twist(0.05, 0.0, P, G)
    heights = []
    for u in np.linspace(0.0, 1.0, 51):
        tr.update(np.full(4, u), np.ones(4, bool), v, w, 0.0, 1.6)
        heights.append(tr.feet[0, 2])
    # neutral: beside the hip (x 0) at the outward reach and depth the foot stood at; 0.8 s ahead at
    # 0.05 m/s is 0.04 m further; the swing aims `press` into the surface (negative: short of it)
    np.testing.assert_allclose(tr.feet[0], [0.04, START[0, 1], START[0, 2] - P.press], atol=1e-9)
    assert max(heights) == pytest.approx(START[0, 2] + P.lift, abs=3e-3)


def test_hugging_puts_the_neutral_points_nearer_the_surface():
    flat = FootTracker(FootPathParams(hug=0.08))
    flat.capture(START)
    np.testing.assert_allclose(flat.neutrals[:, 2], -0.08)
    trunk = FootTracker(FootPathParams(hug=0.08, surface_radius=0.25))
    trunk.capture(START)
    body = hip_to_body(trunk.neutrals, G)
    # on the trunk's circle (foot centres at radius R + foot radius), the body 0.08 m above it
    axis = 0.25 + G.foot_radius + 0.08
    np.testing.assert_allclose(np.hypot(body[:, 1], body[:, 2] + axis), 0.25 + G.foot_radius)


def test_supporting_feet_restore_the_standoff_with_one_translation():
    tr = FootTracker(FootPathParams(hug=0.0, strain_relief=0.0))
    tr.capture(START)
    tr.feet[:, 2] -= 0.01                               # the body drifted 1 cm off the surface
    before = hip_to_body(tr.feet, G)
    for _ in range(200):
        tr.update(np.zeros(4), np.zeros(4, bool), np.zeros(3), np.zeros(3), 0.0, 1.6, gripped=np.ones(4, bool),
                  dt=0.005, measured=tr.feet.copy())
    np.testing.assert_allclose(tr.feet[:, 2], START[:, 2], atol=1e-9)   # back to the neutral depth
    moved = hip_to_body(tr.feet, G) - before
    np.testing.assert_allclose(moved, np.tile(moved[0], (4, 1)), atol=1e-12)   # the same for every foot


def test_leg_phases():
    th = leg_phases(1.0, [1.0, 0.5, 0.25, 0.75], 1.0, 0.75)
    np.testing.assert_allclose(th, np.mod(np.array([0.0, 0.5, 0.75, 0.25]) - 0.125, 1.0))


def gripped(c, t, legs=(0, 1, 2, 3), angle=0.28):
    a = np.array([angle if k in legs else 0.0 for k in range(4)])
    c.observe(t, a, np.zeros(4), np.where(a > 0, 0.0, -1.0))


def settle(c, t0=0.0, legs=(0, 1, 2, 3)):
    for i in range(3):
        gripped(c, t0 + 0.05 * i, legs)
    return t0 + 0.1


DT = 0.05
NONE = np.zeros(4, bool)
LEG1 = np.array([True, False, False, False])


def test_grip_needs_the_claw_to_settle():
    c = ClawCoordinator(ClawParams(settle_time=0.06))
    gripped(c, 0.0)
    assert not any(c.gripping)
    gripped(c, 0.1)
    assert all(c.gripping)


def test_claw_never_opens_with_too_few_grips():
    c = ClawCoordinator(ClawParams())
    settle(c, legs=(0, 1, 3))                       # LEG3 not gripping
    assert not c.step(0.1, DT, LEG1, 0.5, np.zeros(4))  # LEG1 due: only 2 others grip -> the gait waits
    assert c.state[0] == LegState.STANCE and c.claw_cmd[0] == 0.0
    assert 'LEG1 waits to lift off' in c.hold_reason
    settle(c, 0.2)
    assert c.step(0.3, DT, LEG1, 0.5, np.zeros(4))      # the lift-off stayed due; now it goes
    assert c.state[0] == LegState.SWING and c.claw_cmd[0] > 0


def test_two_legs_due_in_one_tick_never_open_together():
    c = ClawCoordinator(ClawParams())
    t = settle(c)
    assert c.step(t, DT, np.array([True, True, False, False]), 0.5, np.zeros(4)) is False
    assert [c.claw_cmd[k] > 0 for k in range(4)] == [True, False, False, False]
    assert c.gripping[0] is False                       # a leg commanded open counts as not gripping at once
    assert c.n_gripping() == 3


@given(seq=st.lists(st.tuples(st.lists(st.booleans(), min_size=4, max_size=4),
                              st.lists(st.booleans(), min_size=4, max_size=4)), min_size=1, max_size=60))
@settings(max_examples=80, deadline=None)
def test_invariant_holds_for_any_window_and_grip_sequence(seq):
    """Whatever the phases ask and whatever the claws report, never fewer than 3 judged gripping
    while any claw is commanded open."""
    c = ClawCoordinator(ClawParams(settle_time=0.0))
    t = 0.0
    for window, grips in seq:
        a = np.array([0.28 if (g and c.claw_cmd[k] == 0.0) else (0.8 if c.claw_cmd[k] else 0.0)
                      for k, g in enumerate(grips)])
        c.observe(t, a, np.zeros(4), np.where(a > 0, 0.0, -1.0))
        c.step(t, DT, np.array(window), 0.2, np.where(a > 0, 0.0, -1.0))
        opened = sum(c.claw_cmd > 0)
        opened_now = [k for k in range(4) if c.claw_cmd[k] > 0 and c.state[k] == LegState.SWING and c.since[k] == t]
        for k in opened_now:
            assert c.n_gripping(exclude=k) >= 3
        assert opened <= 1 or c.n_gripping() < 3      # two open only when grips were lost, never by opening
        t += DT


def test_a_landed_foot_reaches_until_the_surface_stops_it_then_closes():
    c = ClawCoordinator(ClawParams(settle_time=0.0))
    t = settle(c)
    c.step(t, DT, LEG1, 0.5, np.zeros(4))
    while c.state[0] == LegState.SWING:
        t += DT
        assert c.step(t, DT, LEG1, 0.5, np.zeros(4))
    assert c.state[0] == LegState.REACH and c.claw_cmd[0] > 0.0     # claw still open
    free = np.zeros(4, bool)
    for _ in range(4):                                  # not on the surface yet: it goes on, claw open
        t += DT
        assert c.step(t, DT, NONE, 0.5, np.zeros(4), contact=free)
    assert c.state[0] == LegState.REACH and c.reached[0] > 0.0
    on = np.array([True, False, False, False])
    for _ in range(c.p.contact_frames):                  # blocked for contact_frames frames: close
        t += DT
        c.step(t, DT, NONE, 0.5, np.zeros(4), contact=on)
    assert c.state[0] == LegState.TOUCHDOWN and c.claw_cmd[0] == 0.0


def test_reach_gives_up_at_its_depth():
    c = ClawCoordinator(ClawParams(settle_time=0.0, reach_depth=0.01, reach_speed=0.05))
    c.state[0], c.since[0] = LegState.REACH, 0.0
    t = 0.0
    while c.state[0] == LegState.REACH and t < 2.0:
        t += DT
        c.step(t, DT, NONE, 0.5, np.zeros(4), contact=np.zeros(4, bool))
    assert c.state[0] == LegState.TOUCHDOWN and c.reached[0] >= 0.01 and t < 1.0


def test_touchdown_does_not_hold_the_gait():
    c = ClawCoordinator(ClawParams(settle_time=0.0))
    t = settle(c)
    c.step(t, DT, LEG1, 0.5, np.zeros(4))
    while c.state[0] in (LegState.SWING, LegState.REACH):
        t += DT
        assert c.step(t, DT, LEG1, 0.5, np.zeros(4))    # contact None: every landed foot is on the surface
    assert c.state[0] == LegState.TOUCHDOWN and c.claw_cmd[0] == 0.0
    assert c.step(t + DT, DT, NONE, 0.5, np.zeros(4))   # closing: the stance feet go on
    gripped(c, t + 2 * DT)
    gripped(c, t + 3 * DT)
    c.step(t + 3 * DT, DT, NONE, 0.5, np.zeros(4))
    assert c.state[0] == LegState.STANCE


def test_missing_support_searches_the_pattern_then_stops_and_reports():
    c = ClawCoordinator(ClawParams(settle_time=0.0, max_tries=5, reopen_time=0.1, reach_settle=0.0))
    t = settle(c)
    c.step(t, DT, LEG1, 0.1, np.zeros(4))
    c.step(t + 0.2, 0.2, LEG1, 0.1, np.zeros(4))        # the swing ends: the foot lands
    for i in range(c.p.contact_frames):                 # on the surface (contact None): closing
        c.step(t + 0.25 + i * DT, DT, NONE, 0.1, np.zeros(4))
    assert c.state[0] == LegState.TOUCHDOWN
    t += 0.4
    offsets = []
    for _ in range(40):
        sw = np.array([-1.0 if c.claw_cmd[0] == 0.0 else 0.0, 0, 0, 0])   # closes on nothing
        gripped(c, t, legs=(1, 2, 3))
        c.step(t, 0.05, NONE, 0.1, sw)
        if c.state[0] == LegState.RETRY and (not offsets or not np.array_equal(offsets[-1], c.search[0])):
            offsets.append(c.search[0].copy())
        t += 0.05
    assert c.state == [LegState.FAILED] * 4
    assert 'LEG1 after 5 tries' in c.report and '3 claws gripping (the robot is held)' in c.report
    assert np.all(c.claw_cmd == 0.0)                   # every claw closed
    step, depth = c.p.search_step, c.p.search_depth
    expect = [np.array([a * step, o * step, d * depth]) for a, o, d in SEARCH_PATTERN[:5]]
    np.testing.assert_allclose(offsets, expect)         # further, outward, inward, deeper, diagonal
    assert {np.sign(o[1]) for o in offsets} >= {-1.0, 1.0}    # both sides


def test_unreachable_search_offsets_are_skipped():
    c = ClawCoordinator(ClawParams(settle_time=0.0, max_tries=4, reopen_time=0.1))
    c.reach_check = lambda k, off: off[1] <= 0.0         # nothing outward is reachable
    c.tries[0] = 0
    assert c._search(0) and c.search[0][0] > 0          # further
    assert c._search(0) and c.search[0][1] < 0          # outward skipped: inward
    assert c._search(0) and c.search[0][2] > 0          # deeper
    # skipped offsets use up no try: the fourth is the next reachable one (further and inward)
    assert c._search(0) and c.search[0][0] > 0 and c.search[0][1] < 0
    assert not c._search(0)                             # tries used up


def test_the_report_says_when_fewer_than_three_claws_hold():
    c = ClawCoordinator(ClawParams(settle_time=0.0, max_tries=1, reopen_time=0.0))
    t = settle(c, legs=(1, 2))
    c.state[0] = LegState.TOUCHDOWN
    c._search(0)
    c.step(t, DT, NONE, 0.1, np.array([-1.0, 0, 0, -1.0]))
    assert 'NOT SECURE' in c.report and '2 claws gripping' in c.report


@pytest.mark.parametrize('how', ['switch', 'closing', 'creeping'])
def test_a_lost_grip_is_detected_reported_and_regripped(how):
    c = ClawCoordinator(ClawParams(reopen_time=0.1))
    t = settle(c)
    assert c.gripping[2]
    if how == 'switch':                                  # slips and shuts at once
        gripped(c, t, legs=(0, 1, 3))
    elif how == 'closing':                               # closes on past the bark
        c.observe(t, np.array([0.28, 0.28, 0.15, 0.28]), np.array([0, 0, -4.0, 0]), np.zeros(4))
    else:                                                # creeps shut over many frames, never fast
        for i, a in enumerate(np.linspace(0.28, 0.2, 20)):
            c.observe(t + 0.005 * i, np.array([0.28, 0.28, a, 0.28]), np.zeros(4), np.zeros(4))
    assert not c.gripping[2]
    assert not c.step(t, DT, NONE, 0.5, np.zeros(4))     # the gait waits
    assert c.state[2] == LegState.RETRY and c.slips == 1 and 'LEG3 lost its grip' in c.last_slip
    assert c.claw_cmd[2] > 0 and not np.any(c.search[2])  # reopens where it is


def test_sensor_noise_is_not_a_slip():
    c = ClawCoordinator(ClawParams())
    t = settle(c)
    rng = np.random.default_rng(0)
    for i in range(400):
        a = 0.28 + rng.normal(0, 0.004, 4)
        c.observe(t + 0.005 * i, a, rng.normal(0, 1.0, 4), np.zeros(4))
    assert all(c.gripping) and not any(c._lost)


def test_open_loop_follows_the_phase_without_waiting():
    c = ClawCoordinator(ClawParams())
    assert c.step(0.0, DT, LEG1, 0.1, np.zeros(4), gated=False)   # nobody grips: it opens anyway
    assert c.state[0] == LegState.SWING
    c.step(0.2, 0.2, LEG1, 0.1, np.zeros(4), gated=False)
    assert c.state[0] == LegState.STANCE                            # no waiting for a grip


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match='max_tries'):
        ClawParams(max_tries=0).validate()
    with pytest.raises(ValueError, match='min_grips'):
        ClawParams(min_grips=5).validate()
    with pytest.raises(ValueError, match='surface_radius'):
        FootPathParams(surface_radius=-1.0).validate()
    with pytest.raises(ValueError, match='duty_factor'):
        FootPathParams(duty_factor=1.0).validate()


# --- the controller's gait timing, with a claw plant that grips whenever a claw is closed ---------
class ClawPlant:
    """Joint sensor frames for a robot whose closed claws always grip bark (angle 0.28 rad)."""

    def frame(self, ctl):
        pos = np.zeros(16)
        if ctl.tracker.feet is not None:
            q1, q2, q3 = ctl.tracker.joint_angles()
            pos[0::4], pos[1::4], pos[2::4] = q1, q2, q3
        pos[3::4] = np.where(ctl.claws.claw_cmd > 0, 0.8, 0.28)
        return pos, np.zeros(16), np.zeros(16)


def run_controller(ctl, plant, t0, t1, dt=0.005):
    t = t0
    while t < t1 - 1e-9:
        ctl.observe(t, *plant.frame(ctl))
        ctl.update(t)
        t += dt
    return t


def bark_controller(**kw):
    ctl = GeneralController(PRESETS['paper-tuned'], params=ControllerParams(leg_mapping='foot', surface='bark'),
                            stand=True, foot=FootPathParams(**kw))
    return ctl


def test_holds_and_stands_never_change_the_gait_timing():
    ctl = bark_controller()
    plant = ClawPlant()
    ctl.set_cmd_vel(0.05, 0.0, 0.0)
    t = run_controller(ctl, plant, 0.0, 12.0)
    period = ctl.period
    ctl.set_cmd_vel(0.0, 0.0, t)                        # stand for 6 s (an inspection)
    t = run_controller(ctl, plant, t, t + 6.0)
    ctl.set_cmd_vel(0.05, 0.0, t)
    run_controller(ctl, plant, t, t + 12.0)
    assert ctl.period == pytest.approx(period, rel=0.02)
    assert period == pytest.approx(ctl.base_period * ctl.time_scale, rel=1e-4)
    # the period follows from the stride: stride / (speed * duty), within the period limits
    assert period == pytest.approx(ctl.foot.stride / (0.05 * ctl.foot.duty_factor), rel=0.05)


def test_speed_changes_keep_the_leg_phases_continuous():
    ctl = bark_controller()
    plant = ClawPlant()
    ctl.set_cmd_vel(0.05, 0.0, 0.0)
    t = run_controller(ctl, plant, 0.0, 5.0)
    before = leg_phases(ctl.sigma, ctl.sigma_up, ctl.base_period, ctl.foot.duty_factor)
    ctl.set_cmd_vel(0.1, 0.0, t)                         # twice as fast: the time scale halves
    ctl.observe(t, *plant.frame(ctl))
    ctl.update(t)
    after = leg_phases(ctl.sigma, ctl.sigma_up, ctl.base_period, ctl.foot.duty_factor)
    step = np.mod(after - before, 1.0)
    assert np.ptp(step) < 1e-9 and step[0] < 0.01     # one tick's advance, the same for every leg: no jump


def test_a_long_hold_while_moving_is_reported_as_a_stall():
    ctl = bark_controller()

    class NeverGrips(ClawPlant):
        def frame(self, c):
            pos, vel, sw = super().frame(c)
            pos[3::4] = np.where(c.claws.claw_cmd > 0, 0.8, 0.0)   # closes on nothing
            return pos, vel, sw
    ctl.set_cmd_vel(0.05, 0.0, 0.0)
    run_controller(ctl, NeverGrips(), 0.0, 5.0)
    assert ctl.stall and 'waits to lift off' in ctl.stall
    assert any(e.level == 'warn' and 'stalled' in e.text for e in ctl.take_events())


def test_node_parameter_defaults_are_the_library_defaults():
    """The node declares every foot-path and claw setting with the library's own default."""
    from kamanbare_general_control.general_control_node import FLOAT_PARAMS, INT_PARAMS
    names = {'foot_duty_factor': 'duty_factor', 'foot_lift': 'lift'}
    foot, claws = FootPathParams(), ClawParams()
    checked = 0
    for name, (default, _, _) in {**FLOAT_PARAMS, **INT_PARAMS}.items():
        attr = names.get(name, name)
        for obj in (foot, claws):
            if hasattr(obj, attr) and name not in ('claw_open',):
                assert getattr(obj, attr) == pytest.approx(default), name
                checked += 1
    assert checked >= 15
