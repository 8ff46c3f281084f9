"""The whole closed loop in one process, without ROS: sim core + motor boards + General Control.

The same ROS-free objects the nodes wrap (``kamanbare_sim.core.SimCore``,
``kamanbare_actuators.boards.MotorBoards``, ``kamanbare_general_control.controller``), stepped in
lockstep at the control period: deterministic for a seed, and much faster than the process graph.
Used for the climbing scenarios, parameter sweeps, the success-rate comparison of open- and
closed-loop CPG, and the README figures. Foot contacts for gait diagrams come from the sim: a
claw that grips, or a foot sphere touching the ground.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import pathlib

import numpy as np
import pybullet as pb

from kamanbare_actuators.boards import BoardParams, MotorBoards
from kamanbare_general_control.climbing import ClawParams, FootPathParams
from kamanbare_general_control.controller import ControllerParams, GeneralController
from kamanbare_general_control.legs import LegMappingParams
from kamanbare_general_control.network import PRESETS
from kamanbare_sim import worlds
from kamanbare_sim.claw import ClawParams as SimClawParams
from kamanbare_sim.core import SimCore, SimParams

ROOT = pathlib.Path(__file__).resolve().parents[4]
URDF = ROOT / 'urdf' / 'kamanbare.urdf'

# name: (sim world, controller settings, claw hold force [N])
SCENARIOS = {
    'walk': (worlds.WorldParams(name='flat'), dict(leg_mapping='paper', surface='ground')),
    # 20 degrees: the body stands 0.13 m above its feet, which are 0.11 m fore and aft of its centre,
    # so without claws it tips over backwards on slopes steeper than about atan(0.11 / 0.13) = 40
    # degrees (at 30 degrees it already tips while stepping); the slope is not bark, claws cannot hold
    # uphill the rear legs carry more of the weight: the walk's commanded duty factor 0.85 leaves the
    # front feet too light to push (0.04 m in 20 s), 0.75 climbs the slope (0.27 m)
    'slope': (worlds.WorldParams(name='slope', slope_angle=20.0, ground_friction=1.2),
              dict(leg_mapping='paper', surface='ground', mapping_duty_factor=0.75)),
    # a 45 degree slope covered in bark (a leaning trunk's face): the claws hold the robot on it
    'slope45': (worlds.WorldParams(name='slope', slope_angle=45.0, slope_bark=True),
                dict(leg_mapping='foot', surface='bark')),
    'wall': (worlds.WorldParams(name='wall'), dict(leg_mapping='foot', surface='bark')),
    'trunk': (worlds.WorldParams(name='tree', tree_radius=0.25), dict(leg_mapping='foot', surface='bark')),
}


@dataclass
class Run:
    t: np.ndarray
    pos: np.ndarray          # base position (K, 3)
    orn: np.ndarray          # base orientation xyzw (K, 4)
    contact: np.ndarray      # (K, 4) foot supported: claw gripping (bark) or touching (ground)
    gripping: np.ndarray     # (K, 4) sim ground truth
    refs: np.ndarray         # (K, 16)
    joints: np.ndarray       # (K, 16)
    h: np.ndarray            # (K, 4) CPG outputs
    events: list = field(default_factory=list)
    status: dict = field(default_factory=dict)
    fell: bool = False
    wall_time: float = 0.0

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def climbed(self, axis=2) -> float:
        return float(self.pos[-1, axis] - self.pos[0, axis])


def run(scenario: str = 'wall', duration: float = 20.0, speed: float = 0.05, turn: float = 0.0,
        feedback: bool = True, seed: int = 0, missing: float = 0.0, hold_force: float = 40.0,
        start_delay: float = 0.5, record_every: int = 4, controller: dict | None = None,
        sim: dict | None = None) -> Run:
    """Run a scenario; the speed command starts after ``start_delay`` s of standing."""
    import time
    world, ctl_kw = SCENARIOS[scenario]
    if missing:
        world = worlds.WorldParams(**{**world.__dict__, 'missing_fraction': missing, 'patch_seed': seed})
    ctl_kw = {**ctl_kw, 'feedback': feedback, **(controller or {})}
    foot_kw = {k: ctl_kw.pop(k) for k in list(ctl_kw) if k in FootPathParams.__dataclass_fields__}
    claw_kw = {k: ctl_kw.pop(k) for k in list(ctl_kw) if k in ClawParams.__dataclass_fields__}
    map_kw = {k[len('mapping_'):]: ctl_kw.pop(k) for k in list(ctl_kw) if k.startswith('mapping_')}
    core = SimCore(str(URDF), SimParams(world=world, seed=seed, claw=SimClawParams(hold_force=hold_force),
                                        **(sim or {})))
    try:
        boards = MotorBoards(core.lower, core.upper, BoardParams())
        ctl = GeneralController(PRESETS['paper-tuned'], mapping=LegMappingParams(**map_kw),
                                params=ControllerParams(**ctl_kw), stand=True,
                                foot=FootPathParams(**foot_kw), claws=ClawParams(**claw_kw))
        dt = core.p.control_dt
        n = int(round(duration / dt))
        rows = []
        t = 0.0
        wall0 = time.perf_counter()
        ground = core.world.ground
        feet = core.foot_link
        for k in range(n):
            if abs(t - start_delay) < dt / 2:
                ctl.set_cmd_vel(speed, turn, t)
            pots = core.potentiometers()
            sw = core.switch_states()
            ctl.observe(t, pots, boards.vel, sw)
            out = ctl.update(t)
            boards.set_references(out.names, out.positions, t)
            core.step(boards.update(t, pots, sw))
            t += dt
            if k % record_every == 0:
                grip = core.gripping()
                if ctl.p.surface == 'bark':
                    contact = grip
                else:
                    contact = [len(pb.getContactPoints(core.robot, core.world.surface, linkIndexA=f,
                                                       physicsClientId=core.client)) > 0
                               or len(pb.getContactPoints(core.robot, ground, linkIndexA=f,
                                                          physicsClientId=core.client)) > 0 for f in feet]
                rows.append((t, *core.base_pos, *core.base_orn, *contact, *grip, *out.positions, *core.q, *out.h))
        arr = np.array(rows, dtype=float)
        r = Run(t=arr[:, 0], pos=arr[:, 1:4], orn=arr[:, 4:8], contact=arr[:, 8:12] > 0.5,
                gripping=arr[:, 12:16] > 0.5, refs=arr[:, 16:32], joints=arr[:, 32:48], h=arr[:, 48:52],
                events=list(core.grip_events), status=ctl.status(), wall_time=time.perf_counter() - wall0)
        # fallen: on bark, fewer than two claws holding at some instant (the sim's ground truth)
        r.fell = bool(ctl.p.surface == 'bark' and r.gripping.sum(axis=1).min() < 2)
        return r
    finally:
        core.close()


def tilt(orn) -> np.ndarray:
    """Angle between the body normal and its starting direction is not needed here; this is the
    roll/pitch magnitude relative to the start orientation [rad]."""
    q0 = orn[0]
    out = []
    for q in orn:
        rel = pb.getDifferenceQuaternion(tuple(q0), tuple(q))
        out.append(2.0 * math.acos(min(1.0, abs(rel[3]))))
    return np.array(out)


def step_response(joint: str, amp: float = 0.3, duration: float = 1.0, tail: int = 40):
    """Step one joint by ``amp`` rad with the tuned motor boards on the sim's motor and robot model
    (flat ground, the others holding). Returns (t [s], normalised response, figures) where figures
    has the 10-90 % rise time [s], the overshoot and the mean steady error over the last ``tail``
    samples (fractions of the step)."""
    from kamanbare_general_control.robot_names import CHANNELS
    core = SimCore(str(URDF), SimParams())
    try:
        boards = MotorBoards(core.lower, core.upper, BoardParams())
        i = CHANNELS.index(joint)
        dt = core.p.control_dt
        ref = np.clip(np.zeros(16), core.lower, core.upper)
        t = 0.0
        for _ in range(100):  # settle on the stance posture
            boards.set_references(CHANNELS, ref, t)
            core.step(boards.update(t, core.potentiometers(), core.switch_states()))
            t += dt
        start = core.q[i]
        ref[i] = start + amp
        trace = []
        for _ in range(int(duration / dt)):
            boards.set_references(CHANNELS, ref, t)
            core.step(boards.update(t, core.potentiometers(), core.switch_states()))
            t += dt
            trace.append(core.q[i])
    finally:
        core.close()
    y = (np.array(trace) - start) / amp
    tt = np.arange(1, len(y) + 1) * dt
    figures = {'rise_time_s': float(tt[np.argmax(y >= 0.9)] - tt[np.argmax(y >= 0.1)]),
               'overshoot': float(max(0.0, y.max() - 1.0)), 'steady_error': float(abs(1.0 - y[-tail:].mean()))}
    return tt, y, figures
