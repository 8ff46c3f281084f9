"""Climbing scenarios on the closed loop (sim core + motor boards + General Control, lockstep).

Run in one process through ``kamanbare_evaluation.offline`` (the same ROS-free objects the nodes
wrap); ``test_climb_graph.py`` checks the wall climb once with the three nodes as processes.
Documented bounds (README, "Climbing"): 20 s of sim time at 0.05 m/s commanded.
"""

import numpy as np
import pytest

from kamanbare_evaluation import offline


def no_slip(run):
    return [e for e in run.events if e[2] == 'slip']


@pytest.mark.parametrize('scenario', ['wall', 'trunk', 'slope45'])
def test_climbs_and_never_falls(scenario):
    r = offline.run(scenario, duration=20.0)
    print(f'{scenario}: climbed {r.climbed():.3f} m in {r.duration:.1f} s, {r.status["no_support_events"]} '
          f'touchdowns without a grip (all recovered), wall time {r.wall_time:.1f} s')
    assert r.climbed() >= (0.15 if scenario != 'slope45' else 0.15 * np.sin(np.radians(45)))
    assert not r.fell
    assert no_slip(r) == []
    assert r.gripping.sum(axis=1).min() >= 3  # never fewer than three claws on the bark


def test_descends_the_wall():
    r = offline.run('wall', duration=20.0, speed=-0.05)
    print(f'descended {-r.climbed():.3f} m')
    assert r.climbed() <= -0.15
    assert not r.fell


def test_missing_support_points_recover_or_stop_but_never_fall():
    r = offline.run('wall', duration=20.0, missing=0.3, seed=3)
    print(f'missing 30 %: climbed {r.climbed():.3f} m, {r.status["no_support_events"]} touchdowns without a '
          f'grip; report: {r.status["support_report"] or "none"}')
    assert not r.fell
    assert int(r.status['no_support_events']) > 0  # it met missing points and searched
    if r.status['support_report']:
        assert 'support point not found' in r.status['support_report']
        assert r.status['claw_states'] == 'FAILED FAILED FAILED FAILED'
    else:
        assert r.climbed() > 0.05


def test_walks_up_a_20_degree_slope():
    r = offline.run('slope', duration=15.0)
    along = r.climbed(0) * np.cos(np.radians(20)) + r.climbed(2) * np.sin(np.radians(20))
    print(f'20 degree slope: {along:.3f} m uphill')
    assert along >= 0.1
    assert offline.tilt(r.orn).max() < 0.5
