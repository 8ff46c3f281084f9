"""The whole closed loop in one process, without ROS: sim core + motor boards + General Control.

Two entry points. :func:`run` steps a fixed speed command (parameter sweeps, the README figures,
the climbing tests). :func:`run_plan` runs a scenario of ``config/graph.yaml`` as ``scripts/run
--offline`` does: the same node parameters (read by :func:`sim_params`, :func:`controller_from`,
:func:`mission_from`), the same mission steps driven by the runner's own
:class:`kamanbare_evaluation.runner_mission.MissionDriver` through an in-process Mission Control
(:class:`LocalMissionControl`: ``kamanbare_mission``'s state machine, gait odometry and sensor
checks), and the same report (:func:`kamanbare_evaluation.report.write_report` on a
:class:`Recording` of the topics the graph run would have recorded).

The same ROS-free objects the nodes wrap (``kamanbare_sim.core.SimCore``,
``kamanbare_actuators.boards.MotorBoards``, ``kamanbare_general_control.controller``), stepped in
lockstep at the control period: deterministic for a seed, and much faster than the process graph.
Used for the climbing scenarios, parameter sweeps, the success-rate comparison of open- and
closed-loop CPG, and the README figures. Foot contacts for gait diagrams come from the sim: a
claw that grips, or a foot sphere touching the ground.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import json
import math
import pathlib

import numpy as np
import pybullet as pb

from kamanbare_actuators.boards import BoardParams, MotorBoards
from kamanbare_description import urdf_path
from kamanbare_general_control.climbing import ClawParams, FootPathParams
from kamanbare_general_control.controller import ControllerParams, GeneralController
from kamanbare_general_control.legs import LegMappingParams
from kamanbare_general_control.network import PRESETS
from kamanbare_sim import worlds
from kamanbare_sim.claw import ClawParams as SimClawParams
from kamanbare_sim.core import SimCore, SimParams

URDF = urdf_path()     # kamanbare_description's installed URDF
GRAVITY_LOWPASS = 0.05  # Mission Control's node low-passes the imu acceleration by this much per reading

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
    'trunk': (worlds.WorldParams(name='tree', tree_radius=0.25),
              dict(leg_mapping='foot', surface='bark', surface_radius=0.25, reach_depth=0.025)),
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
        feedback: bool = True, seed: int = 0, missing: float = 0.0, hold_force: float = 0.0,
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
            ctl.observe(t, pots, boards.vel, sw, boards.duty)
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


def mount(world: str = 'wall', radius: float = 0.25, distance: float = 0.0, duration: float = 60.0,
          seed: int = 0, climb: float = 0.0, start_delay: float = 0.5, controller: dict | None = None,
          dismount_after: float | None = None, settle: float | None = None) -> dict:
    """Start on the ground ``distance`` in front of the wall or a trunk of ``radius``, mount, and (``climb``
    > 0) climb at that speed once mounted, or (``dismount_after``) dismount that many seconds after the
    mount, for ``duration`` s. Returns the outcome with the sim's ground truth: ``grips`` (claws gripping
    bark, every tick), ``mode``, ``report`` (how the last sequence ended), ``fell`` (a grip count that fell
    to zero after a first grip while the robot was not dismounting, or the body dropping 5 cm),
    ``mounted_at`` / ``dismounted_at`` [s], ``pitch_deg`` at the end (body x against the horizontal),
    ``climbed_m`` after the mount, ``stages`` (every stage change of the sequences, with its time),
    ``imu_tilt_deg`` (what Mission Control judges a dismount's end by: the imu low-passed as its node does, over
    the readings of the dismount; one reading at the end when there was none). With ``settle`` the run
    ends that many seconds after the last sequence is over (a mount or dismount that stopped with its
    report, or the dismount's end on the ground) instead of at ``duration``."""
    name = 'tree' if world in ('tree', 'trunk') else world
    w = worlds.WorldParams(name=name, tree_radius=radius, start_on_ground=True, start_distance=distance)
    core = SimCore(str(URDF), SimParams(world=w, seed=seed))
    try:
        boards = MotorBoards(core.lower, core.upper, BoardParams())
        kw = dict(leg_mapping='foot', surface='bark', start_on_ground=True, **(controller or {}))
        foot_kw = {k: kw.pop(k) for k in list(kw) if k in FootPathParams.__dataclass_fields__}
        if name == 'tree':
            foot_kw.setdefault('surface_radius', radius)
        ctl = GeneralController(PRESETS['paper-tuned'], params=ControllerParams(**kw), stand=True,
                                foot=FootPathParams(**foot_kw))
        dt = core.p.control_dt
        grips, z = [], []
        mounted_at = z_mounted = dismounted_at = None
        fell = dismounting = False
        stages, last = [], None
        gravity = None
        over_at = None
        t = 0.0
        for k in range(int(round(duration / dt))):
            if over_at is not None and t >= over_at + settle:
                break
            pots, sw = core.potentiometers(), core.switch_states()
            ctl.observe(t, pots, boards.vel, sw, boards.duty)
            if ctl.wants_imu:
                # the node gets the imu with every sensor frame; here it is read (its noise drawn from the
                # sim's generator) only while the controller has a use for it, the dismount; low-passed as
                # Mission Control's node does for its check of the dismount's end
                acc = core.imu()[2]
                ctl.observe_imu(t, acc)
                gravity = acc if gravity is None else gravity + GRAVITY_LOWPASS * (acc - gravity)
            if k == int(round(start_delay / dt)):
                ok, why = ctl.start_transition('mount', t)
                if not ok:
                    raise RuntimeError(f'mount refused: {why}')
            if mounted_at is None and ctl.mode == 'climbing':
                mounted_at, z_mounted = t, core.base_pos[2]
                if climb:
                    ctl.set_cmd_vel(climb, 0.0, t)
            if (dismount_after is not None and mounted_at is not None and not dismounting
                    and ctl.mode == 'climbing' and t >= mounted_at + dismount_after):
                ok, why = ctl.start_transition('dismount', t)
                if not ok:
                    raise RuntimeError(f'dismount refused: {why}')
                dismounting = True
            if dismounting and dismounted_at is None and ctl.mode == 'ground':
                dismounted_at = t
            tr = ctl.transition
            if tr is not None and (tr.kind, tr.stage) != last:
                last = (tr.kind, tr.stage)
                stages.append((round(t, 2), tr.kind, tr.stage))
            out = ctl.update(t)
            if out is not None:
                boards.set_references(out.names, out.positions, t)
            core.step(boards.update(t, pots, sw))
            t += dt
            n = sum(core.gripping())
            # letting go of the bark is the dismount's job: from then on the ground carries the robot
            fell |= bool(grips and max(grips) > 0 and n == 0 and not dismounting)
            grips.append(n)
            z.append(core.base_pos[2])
            back = int(round(0.5 / dt))
            fell |= len(z) > back and z[-back - 1] - z[-1] > 0.05
            rep = ctl.mount_report or ''
            if settle is not None and over_at is None and (
                    rep.startswith(('mount stopped', 'dismount stopped')) or (dismounting and ctl.mode == 'ground')):
                over_at = t
        r = np.array(pb.getMatrixFromQuaternion(core.base_orn)).reshape(3, 3)
        from kamanbare_mission.fall_detect import tilt_deg
        return {'grips': np.array(grips), 'mode': ctl.mode,
                'imu_tilt_deg': tilt_deg(core.imu()[2] if gravity is None else gravity),
                'report': ctl.mount_report, 'fell': fell,
                'mounted_at': mounted_at, 'dismounted_at': dismounted_at, 'stages': stages,
                'pitch_deg': math.degrees(math.asin(max(-1.0, min(1.0, r[2, 0])))),
                'climbed_m': None if z_mounted is None else core.base_pos[2] - z_mounted,
                'final_gripping': core.gripping(), 'events': list(core.grip_events)}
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
    from kamanbare_description.names import CHANNELS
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


# ---- a scenario of the graph file, in process ------------------------------------------------

class OfflineError(ValueError):
    """A scenario cannot run offline as described (a parameter no object takes, a bad value)."""


def _fields(cls) -> dict:
    return {f.name: f for f in dataclasses.fields(cls)}


# sim node parameters that configure only the node (its clock, pacing, publication rates)
SIM_NODE_ONLY = {'lockstep', 'lockstep_timeout', 'wait_for_first_command', 'real_time_factor', 'urdf_path',
                 'battery_rate', 'env_rate', 'ground_truth_rate', 'diagnostics_period', 'gui',
                 'sensor_topics_rate', 'clock_rate', 'imu_rate'}
# sim node parameters whose SimParams field has another name: name -> (part, field)
SIM_RENAMED = {'world': ('world', 'name'), 'control_period': ('sim', 'control_dt'),
               'battery_capacity': ('battery', 'capacity_ah'), 'start_hour': ('env', 'start_hour')}


def sim_target(name: str):
    """(part, field) that the sim node parameter ``name`` sets: part 'sim' (SimParams), 'world'
    (WorldParams), 'claw' (the sim's ClawParams: parameters ``claw_<field>``), 'battery', 'env';
    ('node', name) for node-only parameters. OfflineError when this sim has no such setting."""
    if name in SIM_NODE_ONLY:
        return 'node', name
    if name in SIM_RENAMED:
        return SIM_RENAMED[name]
    if name in _fields(SimParams) and name not in ('world', 'battery', 'claw', 'env'):
        return 'sim', name
    if name in _fields(worlds.WorldParams):
        return 'world', name
    if name.startswith('claw_'):
        for field_name in (name[len('claw_'):], name):
            if field_name in _fields(SimClawParams):
                return 'claw', field_name
    raise OfflineError(f'sim parameter {name}: this sim has no such setting (no field {name} in SimParams or '
                       f'WorldParams{", nor " + name[5:] + " in the claw model" if name.startswith("claw_") else ""})')


def sim_params(params: dict) -> SimParams:
    """SimParams from the sim node's parameters (the names ``sim_node`` declares)."""
    parts = {'sim': {}, 'world': {}, 'claw': {}, 'battery': {}, 'env': {}}
    for name, value in params.items():
        part, field_name = sim_target(name)
        if part != 'node':
            parts[part][field_name] = value
    from kamanbare_sim.battery import BatteryParams
    from kamanbare_sim.environment import EnvParams
    try:
        world = worlds.WorldParams(**parts['world'])
        worlds.validate(world)
        return SimParams(world=world, claw=SimClawParams(**parts['claw']), battery=BatteryParams(**parts['battery']),
                         env=EnvParams(**parts['env']), **parts['sim'])
    except (TypeError, ValueError) as e:
        raise OfflineError(f'sim: {e}') from None


def node_parameters(spec) -> dict:
    """A node's parameters as the node gets them: its parameter files (``/**`` or its name), then the
    graph's ``parameters``."""
    import yaml
    out = {}
    for f in spec.params_files:
        data = yaml.safe_load(pathlib.Path(f).read_text()) or {}
        for key in ('/**', spec.name, f'{spec.namespace.strip("/")}/{spec.name}', f'/{spec.namespace.strip("/")}/'
                    f'{spec.name}'):
            out.update((data.get(key) or {}).get('ros__parameters') or {})
    out.update(spec.parameters)
    return out


def controller_from(params: dict) -> GeneralController:
    """General Control's controller from its node parameters (names and defaults of
    ``general_control_node``); OfflineError for a parameter the controller does not take."""
    from kamanbare_general_control import params as gc_params
    from kamanbare_general_control.general_control_node import FLOAT_PARAMS, INT_PARAMS, MAPPING_KEYS, OTHER_PARAMS
    from kamanbare_general_control.locomotion import LocomotionParams
    from kamanbare_general_control.network import CpgConfig
    # every parameter the node declares, with the node's default (its declaration tables)
    v = {k: d[0] for k, d in {**FLOAT_PARAMS, **INT_PARAMS, **OTHER_PARAMS}.items()}
    unknown = sorted(set(params) - set(v))
    if unknown:
        raise OfflineError(f'general_control parameter(s) {", ".join(unknown)}: not known to the controller')
    v.update(params)
    try:
        cfg = CpgConfig(tr=float(v['tr']), ta=float(v['ta']), b=float(v['b']), u0=float(v['u0']),
                        a=-float(v['w_intra']), c=-float(v['w_inter']))
        cfg.validate()
        # the node's own parameter -> settings mapping (kamanbare_general_control.params)
        return GeneralController(
            cfg, v['gait'], LegMappingParams(**{k: float(v[k]) for k in MAPPING_KEYS}),
            LocomotionParams(nominal_speed=float(v['nominal_speed']), track=float(v['track']),
                             max_ratio=float(v['max_speed_ratio'])),
            gc_params.controller_params(v.__getitem__),
            method=str(v['integration_method']), stand=bool(v['stand_until_cmd_vel']), running=bool(v['autostart']),
            feed=np.asarray(v['feed'], float), foot=gc_params.foot_params(v.__getitem__),
            claws=gc_params.claw_params(v.__getitem__))
    except (TypeError, ValueError, RuntimeError) as e:
        raise OfflineError(f'general_control: {e}') from None


def general_control_statuses(ctl: GeneralController) -> list:
    """General Control's /diagnostics statuses [(name, level, message)]: the node's rule (the CPG: WARN
    when stopped or cmd_vel timed out; support: ERROR with the controller's report, else OK)."""
    if not ctl.running:
        cpg = (1, 'CPG stopped (outputs held)')
    elif ctl.cmd_timed_out:
        cpg = (1, 'cmd_vel timed out: standing still')
    else:
        cpg = (0, 'standing, claws closed' if ctl.standing else f'CPG running, {ctl.cpg.gait}')
    report = ctl.claws.report
    support = (2, report) if report else (0, 'supported')
    out = [('general_control: cpg', *cpg), ('general_control: support', *support)]
    if ctl.transition is not None and ctl.transition.state == 'failed':
        out.append(('general_control: mount', 2, ctl.transition.status()))
    return out


MISSION_NODE_ONLY = {'rate_hz': 20.0, 'status_rate_hz': 2.0, 'gait_timeout_s': 1.5, 'yaw_rate_rps': 0.0,
                     'battery_max_voltage': 30.0, 'dismount_max_tilt_deg': 20.0, 'service_wait_s': 5.0}
MISSION_NODE_ONLY_TEXT = ('checkpoint_file',)    # the node's restart checkpoint: nothing restarts in process


def mission_from(params: dict):
    """(MissionStateMachine, GaitOdometry, node-only settings) from Mission Control's parameters."""
    from kamanbare_mission.odometry import GaitOdometry
    from kamanbare_mission.state_machine import MissionConfig, MissionStateMachine
    cfg, odo, node = {}, {}, dict(MISSION_NODE_ONLY)
    for name, value in params.items():
        if name in _fields(MissionConfig) and name != 'monitored':
            cfg[name] = value
        elif name in _fields(GaitOdometry) and not name.startswith('_'):
            odo[name] = value
        elif name in node:
            node[name] = float(value)
        elif name in MISSION_NODE_ONLY_TEXT:
            continue
        else:
            raise OfflineError(f'mission_control parameter {name}: Mission Control has no such setting')
    try:
        return MissionStateMachine(MissionConfig(**cfg)), GaitOdometry(**odo), node
    except (TypeError, ValueError) as e:
        raise OfflineError(f'mission_control: {e}') from None


class LocalInspection:
    """Environmental Inspection in process: checked sensor readings (``kamanbare_mission.sensor_check``),
    samples on request and on its schedule, tagged with Mission Control's height estimate."""

    def __init__(self, params: dict):
        from kamanbare_mission.inspection_node import JSON_KEYS, SENSORS, parameters
        from kamanbare_mission.sensor_check import SamplingSchedule, SensorChecker
        v = {name: spec[0] for name, spec in parameters().items()}     # the node's defaults
        unknown = sorted(set(params) - set(v))
        if unknown:
            raise OfflineError(f'environmental_inspection parameter(s) {", ".join(unknown)}: no such setting')
        v.update(params)
        self.keys = JSON_KEYS
        self.checkers = {name: SensorChecker(name, unit, float(v[f'{name}_min']), float(v[f'{name}_max']),
                                             float(v['silence_timeout_s']), float(v['stuck_timeout_s']),
                                             int(v['stuck_min_readings']), float(v[f'{name}_stuck_tolerance']))
                         for name, _t, _f, unit, _lo, _hi in SENSORS}
        self.schedule = SamplingSchedule(float(v['sample_every_m']), float(v['sample_period_s']))
        self.count = 0

    def feed(self, readings: dict, now: float):
        for name, value in readings.items():
            self.checkers[name].feed(value, now)

    def sample(self, trigger: str, now: float, height: float) -> dict:
        self.schedule.taken(now, height)
        self.count += 1
        record = {'seq': self.count, 'stamp': now, 'trigger': trigger, 'height_m': height,
                  'height_method': 'gait odometry (mission_control)', 'height_valid': True, 'faults': {}}
        for name, c in self.checkers.items():
            value = c.good_value(now)
            record[self.keys[name]] = value
            if value is None:
                record['faults'][name] = c.check(now).reason
        record['valid'] = not record['faults']
        return record


class LocalMissionControl:
    """Mission Control in process: requests (``kamanbare_mission.protocol``) into its state machine,
    gait odometry from the joint sensors, General Control's reports, battery, inspections; its
    statuses as the node publishes them (``status_rate_hz`` and on every change)."""

    def __init__(self, params: dict, ctl: GeneralController, inspection: LocalInspection, accel=None):
        self.sm, self.odometry, self.node = mission_from(params)
        self.ctl, self.inspection = ctl, inspection
        self.accel = accel                # () -> the imu's specific force (body frame), read when a dismount ends
        self.gravity = None               # ... or low-passed as the node does, over the readings fed (imu())
        self.replies: dict = {}
        self.statuses: list = []          # every status published, in order
        self.new_statuses: list = []      # since the driver last took them
        self.samples: list = []
        self.joints: dict = {}
        self.last_inspection = None
        self.now = 0.0
        self._status_due = 0.0

    def command(self, text: str, now: float):
        """One ``mission/command`` message (a request object or an array of them)."""
        from kamanbare_mission import protocol
        self.now = now
        for req in protocol.parse_batch(text, allowed=protocol.MISSION_COMMANDS):
            if isinstance(req, protocol.ProtocolError):
                self.replies[req.id] = protocol.reply_object(req.id, error=(req.code, req.message))
                continue
            before = self.sm.state
            outcome = self.sm.command(req.command, req.args, now)
            if outcome.ok and req.command == 'set_gait' and self.ctl.cpg.gait != self.sm.gait:
                self.ctl.set_gait(self.sm.gait)          # General Control's gait parameter
            self.replies[req.id] = (protocol.reply_object(req.id, outcome.as_dict()) if outcome.ok else
                                    protocol.reply_object(req.id, error=(protocol.REFUSED, outcome.message)))
            self._changed(before)

    def cmd_vel(self):
        """(linear.x, angular.z) Mission Control sends General Control."""
        v = self.sm.velocity()
        return v, (self.node['yaw_rate_rps'] if v != 0.0 else 0.0)

    def joint_states(self, positions):
        from kamanbare_description.names import CHANNELS
        self.sm.heard('actuators_control', self.now)
        self.joints = dict(zip(CHANNELS, (float(x) for x in positions)))
        self.odometry.update(CHANNELS, positions, count=self.sm.state not in ('mounting', 'dismounting'))

    def report(self, statuses: list, now: float):
        """General Control's /diagnostics statuses [(name, level, message)]."""
        self.sm.heard('general_control', now)
        for name, level, message in statuses:
            if level in (1, 2):
                before = self.sm.state
                part = name[len('general_control'):].lstrip(': ')
                self.sm.on_report(level, f'{part}: {message}' if part else message, now)
                self._changed(before)

    def battery(self, voltage: float, fraction: float, now: float):
        before = self.sm.state
        self.sm.on_battery(voltage, fraction, now)
        self._changed(before)

    def _transitions(self, now: float):
        """Mission Control's mount/dismount requests to General Control (the node: its ``mount`` service)
        and the end of General Control's sequence back."""
        sm = self.sm
        if sm.transition_stop:
            sm.transition_stop = False
            self.ctl.stop_transition(now)
        if sm.transition_requested:
            kind, sm.transition_requested = sm.transition_requested, None
            ok, message = self.ctl.start_transition(kind, now)
            if not ok:
                sm.on_transition(kind, False, f'general_control refused: {message}', now)
        outcome = self.ctl.take_transition_outcome()
        if outcome:
            kind, ok, message = outcome
            if kind == 'dismount' and ok and self.accel is not None:
                # as the node: done only with the body standing level (the low-passed imu; one reading when
                # none was fed)
                from kamanbare_mission.fall_detect import tilt_deg
                tilt = tilt_deg(self.accel() if self.gravity is None else self.gravity)
                limit = float(self.node['dismount_max_tilt_deg'])
                if tilt is not None and tilt > limit:
                    ok, message = False, (f'the sequence ended with the body {tilt:.0f} deg from level (imu): '
                                          f'not standing on the ground')
            sm.on_transition(kind, ok, message, now)
        if sm.height_restart is not None:
            self.odometry.restart(sm.height_restart)
            sm.height_restart = None

    def imu(self, accel) -> None:
        """An imu reading (specific force, body frame), low-passed as Mission Control's node does."""
        a = np.asarray(accel, float)
        self.gravity = a if self.gravity is None else self.gravity + GRAVITY_LOWPASS * (a - self.gravity)

    def tick(self, now: float):
        self.now = now
        self.sm.heard('general_control', now)      # in process, General Control is never silent
        self._transitions(now)
        before = self.sm.state
        self.sm.tick(now, self.odometry.height_m)
        self._changed(before)
        if self.sm.inspection_requested:
            self.sm.inspection_requested = False
            self._take_sample('request', now)
        due = self.inspection.schedule.due(now, self.odometry.height_m)
        if due:
            self._take_sample(due, now)
        if now >= self._status_due:
            self.publish_status(now)

    def _take_sample(self, trigger: str, now: float):
        record = self.inspection.sample(trigger, now, self.odometry.height_m)
        self.samples.append(record)
        self.last_inspection = record
        if trigger == 'request':
            ok = any(record[k] is not None for k in self.inspection.keys.values())
            before = self.sm.state
            self.sm.inspection_done(ok, 'sample taken' if ok else json.dumps(record['faults']), now)
            self._changed(before)

    def _changed(self, before: str):
        if self.sm.state != before:
            self.publish_status(self.now)

    def publish_status(self, now: float):
        from kamanbare_mission.status_msg import legs_object
        self._status_due = now + 1.0 / self.node['status_rate_hz']
        s = self.sm.snapshot()
        support = self.odometry.claw_support_max_rad
        legs = legs_object(self.joints, lambda _claw, angle: angle <= support)
        s.update(stamp=now, joints=dict(self.joints), legs=legs, odometry=self.odometry.snapshot(),
                 last_inspection=self.last_inspection, inspections=len(self.samples))
        self.statuses.append(s)
        self.new_statuses.append(s)

    def diagnostics(self) -> tuple:
        sm = self.sm
        level = 2 if sm.state == 'fault' else 1 if (sm.battery == 'low' or (
            sm.state == 'holding' and sm.reason.startswith('general_control'))) else 0
        return ('mission_control: mission', level, f'{sm.state}: {sm.reason}')


@dataclass
class Recording:
    """What the graph run's bag holds, as :class:`kamanbare_evaluation.report.BagData` has it: the
    same series (sim time stamps), so the report reads either."""
    ns: str = '/kamanbare'
    t0: float = 0.0
    cpg: list = field(default_factory=list)
    refs: list = field(default_factory=list)
    js: list = field(default_factory=list)
    odom: list = field(default_factory=list)
    claws: list = field(default_factory=list)
    battery: list = field(default_factory=list)
    status: list = field(default_factory=list)
    samples: list = field(default_factory=list)
    diag: list = field(default_factory=list)
    names: dict = field(default_factory=dict)

    @property
    def counts(self) -> dict:
        n = {'cpg/output': self.cpg, 'joint_references': self.refs, 'joint_states': self.js,
             'ground_truth/odom': self.odom, 'ground_truth/claws': self.claws, 'battery': self.battery,
             'mission/status': self.status, 'inspection/sample': self.samples}
        out = {f'{self.ns}/{k}': len(v) for k, v in n.items() if v}
        if self.diag:
            out['/diagnostics'] = len(self.diag)
        return out


# offline recording rates (the graph run's: cpg/output 200 Hz, joint topics 200 Hz, odometry 50 Hz)
RECORD_JOINTS_EVERY = 4         # control ticks: joint_references and joint_states at 50 Hz
RECORD_ODOM_EVERY = 4           # ground_truth/odom at 50 Hz, as the sim node
SLOW_EVERY = 20                 # battery and ground_truth/claws at 10 Hz (and on every grip event)
MISSION_START_S = 1.0           # the mission starts after this much standing (the graph run: once ready)


def run_plan(plan, duration: float | None = None, after_mission: float = 1.0, log=print,
             progress_every: float = 10.0):
    """Run a resolved graph plan (:func:`kamanbare_bringup.graph.resolve`) in process.

    Returns (Recording, facts): ``facts`` has the mission driver's results and how the run ended.
    ``duration``: sim seconds after the mission starts (None: the plan's; 0: until the mission ends).
    """
    import time

    from kamanbare_description.names import CHANNELS

    from .runner_mission import LocalMissionClient, MissionDriver
    names = {n.name for n in plan.nodes}
    for needed in ('sim', 'general_control', 'actuators_control'):
        if needed not in names:
            raise OfflineError(f'the graph has no {needed} node')
    duration = plan.duration if duration is None else duration
    if not duration and not plan.mission:
        raise OfflineError('a scenario without a mission needs --duration offline (it would never end)')
    simp = sim_params(node_parameters(plan.node('sim')))
    simp = dataclasses.replace(simp, gui=False)
    ctl = controller_from(node_parameters(plan.node('general_control')))
    inspection = LocalInspection(node_parameters(plan.node('environmental_inspection'))
                                 if 'environmental_inspection' in names else {})
    mc = LocalMissionControl(node_parameters(plan.node('mission_control')) if 'mission_control' in names else {},
                             ctl, inspection, accel=lambda: core.imu()[2])     # the sim, made below
    rec = Recording(ns=plan.namespace, names={'joint_references': list(CHANNELS), 'joint_states': list(CHANNELS)})
    client = LocalMissionClient(mc)       # goals and commands as Mission Control's actions and services take them
    driver = MissionDriver(plan.mission, client, log=lambda m: log(f'mission {m}'))
    core = SimCore(str(URDF), simp)
    wall0 = time.perf_counter()
    ended_by = None
    try:
        boards = MotorBoards(core.lower, core.upper, BoardParams())
        dt = core.p.control_dt
        mc_every = max(1, int(round(1.0 / mc.node['rate_hz'] / dt)))
        diag_every = max(1, int(round(1.0 / dt)))
        env_every = max(1, int(round(0.5 / dt)))
        done_at = None
        next_progress = MISSION_START_S
        k = 0
        while True:
            t = core.t
            pots = core.potentiometers()
            sw = core.switch_states()
            ctl.observe(t, pots, boards.vel, sw, boards.duty)
            if ctl.wants_imu:
                acc = core.imu()[2]                     # as in mount(): read while the dismount uses it
                ctl.observe_imu(t, acc)
                mc.imu(acc)
            mc.now = t
            mc.joint_states(pots)
            if k % env_every == 0:
                temp, rh, lux = core.environment()
                inspection.feed({'temperature': temp, 'humidity': rh, 'illuminance': lux}, t)
            if k % SLOW_EVERY == 0:
                mc.battery(float(core.battery.voltage), float(core.battery.soc), t)
                rec.battery.append((t, float(core.battery.voltage), float(core.battery.soc)))
            if k % diag_every == 0:
                statuses = general_control_statuses(ctl)
                mc.report(statuses, t)
                rec.diag.extend((t, *s) for s in statuses)
                rec.diag.append((t, *mc.diagnostics()))
            if k % mc_every == 0:
                mc.tick(t)
                client.update(t)
                if t >= MISSION_START_S - 1e-9:
                    statuses, mc.new_statuses = mc.new_statuses, []
                    driver.update(t, statuses)
                ctl.set_cmd_vel(*mc.cmd_vel(), t)          # Mission Control's cmd_vel, every tick
            out = ctl.update(t)
            boards.set_references(out.names, out.positions, t)
            duty = boards.update(t, pots, sw)
            rec.cpg.append((t, [float(x) for x in out.h]))
            if k % RECORD_JOINTS_EVERY == 0:
                rec.refs.append((t, dict(zip(out.names, (float(x) for x in out.positions)))))
                rec.js.append((t, dict(zip(CHANNELS, (float(x) for x in pots)))))
            if k % RECORD_ODOM_EVERY == 0:
                rec.odom.append((t, *(float(x) for x in core.base_pos), tuple(float(x) for x in core.base_orn)))
            events = len(core.grip_events)
            core.step(duty)
            k += 1
            if k % SLOW_EVERY == 0 or len(core.grip_events) != events:
                rec.claws.append((core.t, {CHANNELS[i]: float(g.state) for i, g in zip(core.claw_idx, core.claws)}))
            now = core.t
            if now >= next_progress:
                next_progress += progress_every
                st = mc.sm
                log(f'[offline] t {now - MISSION_START_S:6.1f} s | {driver.describe()} | state {st.state} | '
                    f'height {mc.odometry.height_m:.3f} m, true {core.base_pos[2] - rec.odom[0][3]:+.3f} m | claws '
                    + ''.join('G' if g else 'o' for g in core.gripping()))
            if duration and now - MISSION_START_S >= duration:
                ended_by = f'duration {duration:g} s of sim time'
                break
            if plan.mission and driver.done:
                done_at = now if done_at is None else done_at
                if now - done_at >= after_mission:
                    ended_by = 'mission ' + ('failed' if driver.failed else 'done')
                    break
    except KeyboardInterrupt:            # Ctrl-C: the report of what ran so far
        ended_by = 'SIGINT received'
    finally:
        core.close()
    rec.status = mc.statuses
    rec.samples = mc.samples
    facts = {'ended_by': ended_by, 'driver': driver, 'mission_start': MISSION_START_S, 'sim_end': core.t,
             'wall_time_s': time.perf_counter() - wall0}
    return rec, facts
