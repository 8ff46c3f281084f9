"""Mounting from the ground in the in-process closed loop (sim ground truth), and Mission Control's
mount command wired to General Control."""

from concurrent.futures import ProcessPoolExecutor
import json

import numpy as np
import pytest

from kamanbare_evaluation import offline
from kamanbare_general_control.dismounting import DONE


def grip_trace_ok(grips) -> bool:
    """The gripping count only grows until three claws grip; from then on it never drops below three."""
    g = np.asarray(grips)
    three = np.flatnonzero(g >= 3)
    before = g if not len(three) else g[:three[0]]
    return bool(np.all(np.diff(before) >= 0) and (not len(three) or g[three[0]:].min() >= 3))


@pytest.mark.graph
def test_mount_a_wall_from_the_ground_and_dismount():
    """On the wall the mount succeeds on most seeds (README, Mounting): every run either mounts (four
    claws, the body up the wall; from the third grip on never fewer than three) or stops with a report,
    claws closed, and none falls (a front claw that slips while the other front foot steps to its climbing
    place can leave two claws holding: the open point). A mounted robot is then told to dismount: it either
    runs its sequence to the end, standing level on the ground with no claw on the bark (the sequence reads
    the imu: the front claws open only with the body low and clear of the wall, and the claws close only
    with it level), or stops with a report; and never falls while three claws should hold it. (How often it
    ends level is measured in the README, Dismounting.) The seeds run side by side, one process each."""
    mounted = 0
    with ProcessPoolExecutor(2) as ex:
        runs = [ex.submit(offline.mount, 'wall', distance=0.0, duration=140.0, seed=seed, dismount_after=1.0,
                          settle=2.0) for seed in range(4)]
    for seed, run in enumerate(runs):
        r = run.result()
        assert not r['fell'], (seed, r['report'])
        if r['mounted_at'] is None:
            assert r['report'].startswith('mount stopped at '), r['report']
            continue
        mounted += 1
        g = np.asarray(r['grips'])
        up = int(round(r['mounted_at'] / 0.005))
        assert grip_trace_ok(g[:up + 1]), seed
        stages = [s for _t, kind, s in r['stages'] if kind == 'dismount']
        assert stages and stages[0] == 'probe LEG3', r['stages']
        # until the rear claws are let go, three claws grip at every tick (ground truth)
        t_release = next((t for t, kind, s in r['stages'] if kind == 'dismount' and s.startswith('release')), None)
        end = int(round(t_release / 0.005)) if t_release is not None else len(g)
        assert g[up + 1:end].min() >= 3, seed
        if r['mode'] == 'ground':
            assert r['report'].startswith('dismounted'), r['report']
            assert not any(r['final_gripping'])
            # the sequence's last stage is 'sit' here: the controller drops a finished dismount in the very
            # update that ends it, so the recorder (which reads the stage before each update) never sees 'done'
            assert stages[-1] == 'sit' and r['report'] == DONE, (stages, r['report'])
            # done only standing level: the truth and the imu (Mission Control's check) agree
            assert abs(r['pitch_deg']) < 20.0 and r['imu_tilt_deg'] <= 20.0, (seed, r['imu_tilt_deg'], r['pitch_deg'])
        else:
            assert r['report'].startswith('dismount stopped at '), r['report']
            if stages[-1] in ('release LEG2', 'release LEG1', 'sit'):
                # stopped after the front claws opened: none of them closed on the bark again
                assert not any(r['final_gripping']), (seed, r['report'])
    assert mounted >= 2


@pytest.mark.graph
def test_wall_mount_on_other_seeds_mounts_or_stops_with_a_report():
    """Seeds the mount was not looked at on: it either mounts (four claws gripping, the body up the wall,
    the gripping count growing until three grip and never below three from then until the hand-over) or
    stops with a report naming the stage, its claws closed; it never falls. Side by side, one process each."""
    with ProcessPoolExecutor(2) as ex:
        runs = {seed: ex.submit(offline.mount, 'wall', distance=0.0, duration=65.0, seed=seed, settle=1.0)
                for seed in (12, 13)}
    for seed, run in runs.items():
        check_other_seed(seed, run.result())


def check_other_seed(seed, r):
    assert not r['fell'], (seed, r['report'])
    if r['mounted_at'] is None:
        assert r['mode'] == 'mounting'
        if r['report']:                      # '' : still under way at the end of the run
            assert r['report'].startswith('mount stopped at ') and 'claws closed' in r['report'], r['report']
        return
    assert r['mode'] == 'climbing' and r['report'] == 'mounted'
    up = int(round(r['mounted_at'] / 0.005))
    assert grip_trace_ok(np.asarray(r['grips'])[:up + 1]), seed
    assert 80.0 < r['pitch_deg'] < 100.0


@pytest.mark.graph
@pytest.mark.parametrize('radius', [0.5, 1.0])
def test_mount_on_a_trunk_completes_or_stops_safely(radius):
    """On trunks the front claws do not all hook yet (README, Mounting): whatever the outcome, the
    sequence either ends with four claws gripping or stops with a report naming the stage, its claws
    closed, and the robot never falls and never holds fewer claws than the grip rule allows."""
    r = offline.mount('trunk', radius=radius, distance=0.0, duration=75.0, settle=1.0)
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
