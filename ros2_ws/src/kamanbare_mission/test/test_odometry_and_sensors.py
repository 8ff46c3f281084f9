"""Gait odometry and the sensor checks, without ROS."""

import math

import pytest

from kamanbare_description.kinematics import LegGeometry
from kamanbare_mission.odometry import CLAWS, HIPS, GaitOdometry, foot_forward
from kamanbare_mission.sensor_check import ERROR, OK, WARN, SamplingSchedule, SensorChecker

NAMES = list(HIPS) + list(CLAWS)


def fake_gait(steps, dtheta=0.01, amp=0.3, stance_legs=4):
    """Legs sweep from +amp to -amp gripping, then swing back with the claw open (staggered)."""
    thetas = [amp - k * amp / 2 for k in range(4)]
    for _ in range(steps):
        claws = []
        for k in range(4):
            thetas[k] -= dtheta
            if abs(thetas[k]) > amp:
                thetas[k] = amp if dtheta > 0 else -amp
                claws.append(0.8)          # this message: claw open at the start of the new stride
            else:
                claws.append(0.0 if k < stance_legs else 0.8)
        yield list(thetas) + claws


def test_foot_kinematics():
    assert foot_forward(0.0, 0.0, 0.0) == 0.0
    assert foot_forward(math.pi / 2, 0.0, 0.0) == pytest.approx(0.14)
    assert foot_forward(math.pi / 2, 0.0, 0.3) < 0.14           # knee flexed: foot nearer
    assert foot_forward(math.pi / 2, 0.3, 0.3) == pytest.approx(0.04 + 0.1 * math.cos(0.3))


def test_knee_motion_in_stance_moves_the_body():
    odo = GaitOdometry()
    names = NAMES + ['j12', 'j13', 'j22', 'j23', 'j32', 'j33', 'j42', 'j43']
    for q3 in (0.0, 0.1, 0.2):       # all hips at +0.5 rad, knees flex together, claws closed
        odo.update(names, [0.5] * 4 + [0.0] * 4 + [0.0, q3] * 4)
    expected = foot_forward(0.5, 0, 0) - foot_forward(0.5, 0, 0.2)
    assert odo.distance_m == pytest.approx(expected) and expected > 0


def test_odometry_integrates_stance_hip_motion():
    odo = GaitOdometry(geometry=LegGeometry(a1=0.2, a2=0.0, a3=0.0))
    for pos in fake_gait(1000):
        h = odo.update(NAMES, pos)
    # 1000 steps of 0.01 rad near theta~0: about 0.2 * 10 rad * cos(~0.15) of advance
    assert 1.6 < h < 2.0
    assert sum(odo.strides) > 10


def test_odometry_does_not_count_what_it_is_told_is_not_the_gait():
    """A mount or dismount moves the legs its own way: with count=False the estimate stays, and
    counting resumes from the posture the legs then have (no jump)."""
    odo = GaitOdometry(geometry=LegGeometry(a1=0.2, a2=0.0, a3=0.0))
    gait = list(fake_gait(600))
    for pos in gait[:200]:
        odo.update(NAMES, pos)
    h = odo.height_m
    for pos in gait[200:400]:
        assert odo.update(NAMES, pos, count=False) == h
    for pos in gait[400:]:
        odo.update(NAMES, pos)
    assert odo.height_m > h
    ref = GaitOdometry(geometry=LegGeometry(a1=0.2, a2=0.0, a3=0.0))
    for pos in gait[:200] + gait[400:]:
        ref.update(NAMES, pos)
    # the first update after the pause takes the jump from gait[199] to gait[400] as a step: the paused one
    # counts from gait[399] instead, so it counts no more than a run without the pause
    assert odo.height_m <= ref.height_m + 1e-9


def test_odometry_backwards_and_pitch():
    odo = GaitOdometry(geometry=LegGeometry(a1=0.2, a2=0.0, a3=0.0), surface_pitch_rad=math.pi / 6)
    for pos in fake_gait(500, dtheta=-0.01):
        odo.update(NAMES, pos)
    assert odo.distance_m < -0.5
    assert odo.height_m == pytest.approx(0.5 * odo.distance_m)


def test_odometry_needs_support_and_ignores_bad_messages():
    odo = GaitOdometry()
    for pos in fake_gait(200, stance_legs=1):
        odo.update(NAMES, pos)
    assert odo.height_m == 0.0
    odo.update(['j11'], [0.1])
    odo.update(NAMES, [math.nan] * 8)
    assert odo.ignored == 2


def check(**kw):
    c = SensorChecker('temperature', 'degC', -40.0, 85.0, silence_timeout_s=2.0, stuck_timeout_s=3.0,
                      stuck_min_readings=5, **kw)
    c.start(0.0)
    return c


def test_sensor_good_out_of_range_nan():
    c = check()
    assert c.feed(21.5, 0.1).level == OK and c.good_value(0.2) == 21.5
    v = c.feed(120.0, 0.3)
    assert v.level == ERROR and 'out of range' in v.reason and c.good_value(0.3) is None
    assert c.feed(float('nan'), 0.4).level == ERROR and c.good_value(0.4) is None
    assert c.feed(22.0, 0.5).ok


def test_sensor_stuck_detected_and_recovers():
    c = check()
    t = 0.0
    for _ in range(40):
        t += 0.1
        v = c.feed(20.0, t)
    assert v.level == WARN and 'stuck' in v.reason and c.good_value(t) is None
    assert c.feed(20.3, t + 0.1).ok


def test_sensor_noise_is_not_stuck():
    c = check()
    for i in range(100):
        assert c.feed(20.0 + 0.01 * (i % 3), 0.1 * i).ok


def test_sensor_silence():
    c = check()
    assert c.check(1.0).ok
    v = c.check(2.5)
    assert v.level == ERROR and 'no reading yet' in v.reason
    c.feed(20.0, 3.0)
    assert c.check(4.0).ok
    assert c.check(5.5).level == ERROR and c.good_value(5.5) is None


def test_sampling_schedule():
    s = SamplingSchedule(every_m=0.1, every_s=10.0)
    assert s.due(0.0, 0.0) is None
    assert s.due(1.0, 0.05) is None
    assert s.due(2.0, 0.1) == 'height'
    s.taken(2.0, 0.1)
    assert s.due(11.9, 0.15) is None
    assert s.due(12.1, 0.15) == 'period'
    off = SamplingSchedule(every_m=0.0, every_s=0.0)
    off.due(0.0, 0.0)
    assert off.due(1e6, 1e3) is None


def test_schedule_without_a_valid_height_samples_by_period_only():
    s = SamplingSchedule(every_m=0.1, every_s=10.0)
    assert s.due(0.0, 0.3) is None
    assert s.due(1.0, None) is None                # invalid height: never a height trigger
    assert s.due(10.5, None) == 'period'
    s.taken(10.5, None)
    assert s.due(11.0, 0.35) is None               # the last valid height (0.3) still counts ...
    assert s.due(11.5, 0.45) == 'height'           # ... and a valid one resumes the height trigger
    s2 = SamplingSchedule(every_m=0.1, every_s=10.0)
    s2.due(0.0, None)
    assert s2.due(1.0, 0.5) is None and s2.due(2.0, 0.65) == 'height'


def test_odometry_restart():
    from kamanbare_mission.odometry import GaitOdometry
    o = GaitOdometry(initial_height_m=0.2)
    o.distance_m = 0.3
    o.restart(0.0)
    assert o.height_m == 0.0 and o.distance_m == 0.0
