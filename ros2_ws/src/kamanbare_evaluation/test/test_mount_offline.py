"""Mounting from the ground in the in-process closed loop (sim ground truth), and Mission Control's
mount command wired to General Control."""

import json

import numpy as np
import pytest

from kamanbare_evaluation import offline


def grip_trace_ok(grips) -> bool:
    """The gripping count only grows until three claws grip; from then on it never drops below three."""
    g = np.asarray(grips)
    three = np.flatnonzero(g >= 3)
    before = g if not len(three) else g[:three[0]]
    return bool(np.all(np.diff(before) >= 0) and (not len(three) or g[three[0]:].min() >= 3))


@pytest.mark.graph
def test_mount_a_wall_from_the_ground():
    """On the wall the mount succeeds on about half of the seeds (README, Mounting: 4 of seeds 0-7);
    every run either mounts (four claws, the body up the wall; from the third grip on never fewer than
    three) or stops with a report, claws closed, and none falls (a slip can leave two claws holding)."""
    mounted = 0
    for seed in range(4):
        r = offline.mount('wall', distance=0.0, duration=65.0, seed=seed)
        assert not r['fell'], (seed, r['report'])
        if r['mode'] == 'climbing':
            assert r['report'].startswith('mounted') and all(r['final_gripping'])
            assert grip_trace_ok(r['grips'])
            assert r['pitch_deg'] > 75.0                # the body stands up the wall
            mounted += 1
        else:
            assert r['report'].startswith('mount stopped at '), r['report']
    assert mounted >= 2


@pytest.mark.graph
@pytest.mark.parametrize('radius', [0.5, 1.0])
def test_mount_on_a_trunk_completes_or_stops_safely(radius):
    """On trunks the front claws do not all hook yet (README, Mounting): whatever the outcome, the
    sequence either ends with four claws gripping or stops with a report naming the stage, its claws
    closed, and the robot never falls and never holds fewer claws than the grip rule allows."""
    r = offline.mount('trunk', radius=radius, distance=0.0, duration=40.0)
    assert not r['fell'] and grip_trace_ok(r['grips'])
    if r['mode'] == 'climbing':
        assert all(r['final_gripping'])
    else:
        assert r['report'].startswith('mount stopped at '), r['report']


def test_mission_control_mount_is_refused_on_the_surface_and_reaches_general_control():
    from kamanbare_general_control.controller import ControllerParams, GeneralController
    from kamanbare_general_control.network import PRESETS
    on_bark = GeneralController(PRESETS['paper-tuned'], params=ControllerParams(leg_mapping='foot', surface='bark'))
    mc = offline.LocalMissionControl({}, on_bark, offline.LocalInspection({}))
    mc.command(json.dumps({'id': 1, 'command': 'mount'}), 0.0)
    assert 'already on the surface' in mc.replies[1]['error']['message']
    # on the ground, but General Control has no sensor frame yet: it refuses and Mission Control says why
    ground = GeneralController(PRESETS['paper-tuned'],
                               params=ControllerParams(leg_mapping='foot', surface='bark', start_on_ground=True))
    mc = offline.LocalMissionControl({'start_on_ground': True}, ground, offline.LocalInspection({}))
    mc.command(json.dumps({'id': 2, 'command': 'climb_to', 'args': {'height': 0.5}}), 0.0)
    assert 'mount first' in mc.replies[2]['error']['message']
    mc.command(json.dumps({'id': 3, 'command': 'mount'}), 0.0)
    assert mc.replies[3]['result']['state'] == 'mounting'
    mc.tick(0.05)
    assert mc.sm.state == 'fault' and 'general_control refused' in mc.sm.reason and ground.mode == 'ground'
