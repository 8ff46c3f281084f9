"""Test helpers: sensor traces of the in-process closed loop, with the sim's ground truth beside them.

Not a test module (no ``test_`` prefix). The loop is the offline one (``kamanbare_evaluation.offline``:
SimCore + MotorBoards + GeneralController stepped in lockstep at the control period), recording
every tick what the robot's own sensors give (``SimCore.imu()``: what the sim node publishes on
``imu``; the claw potentiometers and end switches) and, apart, the ground truth (base height and
vertical speed, which claws really grip). A fall is provoked honestly: from ``open_at`` on the
motor boards' duty of the claws in ``open_claws`` is forced to +1 (driven open), as a failed claw
driver or a controller fault would; nothing else is touched. Deterministic for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from kamanbare_actuators.boards import BoardParams, MotorBoards
from kamanbare_evaluation import offline
from kamanbare_general_control.climbing import ClawParams, FootPathParams
from kamanbare_general_control.controller import ControllerParams, GeneralController
from kamanbare_general_control.legs import LegMappingParams
from kamanbare_general_control.network import PRESETS
from kamanbare_sim.claw import ClawParams as SimClawParams
from kamanbare_sim.core import SimCore, SimParams

CLAW_CHANNELS = (3, 7, 11, 15)        # claw1..claw4 in CHANNELS order


@dataclass
class Trace:
    t: np.ndarray            # (K,) tick times [s]
    accel: np.ndarray        # (K, 3) IMU specific force, body frame [m/s^2]
    gyro: np.ndarray         # (K, 3) IMU angular velocity, body frame [rad/s]
    orientation: np.ndarray  # (K, 4) IMU orientation xyzw
    claws: np.ndarray        # (K, 4) claw potentiometer angles [rad]
    switches: np.ndarray     # (K, 4) claw end switch states (-1 lower closed, 0, +1 upper)
    height: np.ndarray       # (K,) ground truth: base height [m]
    vz: np.ndarray           # (K,) ground truth: base vertical speed [m/s]
    gripping: np.ndarray     # (K, 4) ground truth: claws gripping bark
    open_at: float | None = None

    def fall_onset(self, drop_m: float = 0.05, within_s: float = 0.5, speed_mps: float = 0.1) -> float | None:
        """Ground-truth onset of the first fall, or None. A fall is a drop of the base by more than
        ``drop_m`` below its highest point of the preceding ``within_s`` (0.1 m/s on average: no
        commanded motion does that); its onset is the first instant after that highest point at
        which the base moves down faster than ``speed_mps``."""
        n = max(1, int(round(within_s / float(self.t[1] - self.t[0]))))
        for k in range(len(self.t)):
            i0 = max(0, k - n)
            segment = self.height[i0:k + 1]
            if segment.max() - self.height[k] > drop_m:
                j = i0 + int(np.argmax(segment))
                while j < k and self.vz[j] >= -speed_mps:
                    j += 1
                return float(self.t[j])
        return None

# name: (offline scenario, duration [s], record() arguments)
NORMAL = {
    'walk on flat ground': ('walk', 3.0, {}),
    'trot at 0.2 m/s on flat ground': ('walk', 3.0, dict(gait='trot', speed=0.2)),
    'walk and turn on flat ground': ('walk', 3.0, dict(turn=0.3, seed=1)),
    'walk up a 20 degree slope': ('slope', 3.0, {}),
    'climb a bark wall': ('wall', 3.0, dict(seed=2)),
    'descend a bark wall': ('wall', 3.0, dict(speed=-0.05)),
    'stand on a bark wall': ('wall', 2.0, dict(speed=0.0)),
    'climb a trunk and turn': ('trunk', 3.0, dict(turn=0.3)),
    'climb a 45 degree bark slope': ('slope45', 3.0, {}),
    'climb a bark wall at 0.15 m/s': ('wall', 3.0, dict(speed=0.15, seed=4)),
    'descend a trunk at 0.1 m/s': ('trunk', 3.0, dict(speed=-0.1)),
    'climb a wide trunk (radius 1 m) turning at 0.1 m/s': ('trunk', 3.0, dict(speed=0.1, turn=-0.3,
                                                                          world=dict(tree_radius=1.0))),
}
OPEN_AT = 1.5                 # s: when the claws are driven open in FALLS
FALLS = {
    'wall: every claw opens': ('wall', 2.5, dict(open_claws=(0, 1, 2, 3))),
    'wall: the front claws open (peels off backwards)': ('wall', 2.5, dict(open_claws=(0, 1))),
    'wall: the rear claws open (hangs, then falls)': ('wall', 3.5, dict(open_claws=(2, 3))),
    'wall: the left claws open': ('wall', 2.5, dict(open_claws=(0, 2), seed=1)),
    'trunk: the front claws open': ('trunk', 2.5, dict(open_claws=(0, 1), seed=2)),
    'trunk: the right claws open': ('trunk', 2.5, dict(open_claws=(1, 3), seed=3)),
    'thin trunk: three claws open': ('trunk', 2.5, dict(open_claws=(0, 1, 3), world=dict(tree_radius=0.15))),
    '45 degree bark slope: the front claws open': ('slope45', 2.5, dict(open_claws=(0, 1))),
}
# falls of the gait itself (no claw forced open), which depend on the controller of the day
GAIT_FALLS = {
    'wall at 0.2 m/s': ('wall', 3.0, dict(speed=0.2)),
    'trunk at 0.2 m/s': ('trunk', 3.0, dict(speed=0.2)),
    # the upper claw lets go while the other front leg swings (README, climbing: where it stands)
    'climb a thin trunk (radius 0.15 m)': ('trunk', 3.0, dict(world=dict(tree_radius=0.15), seed=3)),
}


def record(scenario: str, duration: float, speed: float = 0.05, turn: float = 0.0, seed: int = 0,
           gait: str = 'walk', open_at: float | None = None, open_claws=(0, 1, 2, 3), world: dict | None = None,
           start_delay: float = 0.5) -> Trace:
    """Run an offline scenario for ``duration`` s of sim time; the speed command starts at ``start_delay``."""
    world_params, ctl_kw = offline.SCENARIOS[scenario][:2]
    if world:
        world_params = replace(world_params, **world)
    ctl_kw = dict(ctl_kw)
    foot_kw = {k: ctl_kw.pop(k) for k in list(ctl_kw) if k in FootPathParams.__dataclass_fields__}
    claw_kw = {k: ctl_kw.pop(k) for k in list(ctl_kw) if k in ClawParams.__dataclass_fields__}
    map_kw = {k[len('mapping_'):]: ctl_kw.pop(k) for k in list(ctl_kw) if k.startswith('mapping_')}
    claw = SimClawParams()             # the sim's grip limits, as the scenarios use them
    if world and 'tree_radius' in world and 'surface_radius' in foot_kw:
        foot_kw['surface_radius'] = world['tree_radius']   # the controller is told the trunk it climbs
    core = SimCore(str(offline.URDF), SimParams(world=world_params, seed=seed, claw=claw))
    try:
        boards = MotorBoards(core.lower, core.upper, BoardParams())
        ctl = GeneralController(PRESETS['paper-tuned'], gait=gait, mapping=LegMappingParams(**map_kw),
                                params=ControllerParams(**ctl_kw), stand=True, foot=FootPathParams(**foot_kw),
                                claws=ClawParams(**claw_kw))
        forced = [CLAW_CHANNELS[k] for k in open_claws]
        dt = core.p.control_dt
        rows = []
        t = 0.0
        for _ in range(int(round(duration / dt))):
            if abs(t - start_delay) < dt / 2:
                ctl.set_cmd_vel(speed, turn, t)
            pots, sw = core.potentiometers(), core.switch_states()
            orn, gyro, acc = core.imu()
            rows.append((t, *acc, *gyro, *orn, *pots[list(CLAW_CHANNELS)], *sw[list(CLAW_CHANNELS)],
                         core.base_pos[2], core.lin_vel[2], *core.gripping()))
            ctl.observe(t, pots, boards.vel, sw)
            out = ctl.update(t)
            boards.set_references(out.names, out.positions, t)
            duty = np.array(boards.update(t, pots, sw), dtype=float)
            if open_at is not None and t >= open_at:
                duty[forced] = 1.0
            core.step(duty)
            t += dt
    finally:
        core.close()
    a = np.array(rows, dtype=float)
    return Trace(t=a[:, 0], accel=a[:, 1:4], gyro=a[:, 4:7], orientation=a[:, 7:11], claws=a[:, 11:15],
                 switches=a[:, 15:19], height=a[:, 19], vz=a[:, 20], gripping=a[:, 21:25] > 0.5, open_at=open_at)


def detect(trace: Trace, detector, use_orientation: bool = True, use_claws: bool = True):
    """Feed a trace tick by tick; returns the first verdict (or None)."""
    for k in range(len(trace.t)):
        t = float(trace.t[k])
        if use_claws:
            detector.update_claws(t, trace.claws[k], trace.switches[k] < 0)
        verdict = detector.update_imu(t, trace.accel[k], trace.gyro[k],
                                      trace.orientation[k] if use_orientation else None)
        if verdict is not None:
            return verdict
    return None


def scenario_trace(table: str, name: str) -> Trace:
    """The trace of one named scenario: table 'normal', 'falls' (claws opened at OPEN_AT) or 'gait'."""
    scenario, duration, kw = {'normal': NORMAL, 'falls': FALLS, 'gait': GAIT_FALLS}[table][name]
    if table == 'falls':
        kw = dict(kw, open_at=OPEN_AT)
    return record(scenario, duration, **kw)


def main():
    """Print each scenario's ground-truth fall onset and the detector's verdict (the README's figures)."""
    from kamanbare_mission.fall_detect import FallDetector
    print(f'{"table":7s} {"scenario":50s} {"onset [s]":>9s} {"verdict [s]":>11s} {"latency [s]":>11s}  reason')
    for table, names in (('falls', FALLS), ('gait', GAIT_FALLS), ('normal', NORMAL)):
        for name in names:
            trace = scenario_trace(table, name)
            onset, verdict = trace.fall_onset(), detect(trace, FallDetector())
            fmt = lambda v: '-' if v is None else f'{v:.3f}'
            latency = None if onset is None or verdict is None else verdict.t - onset
            print(f'{table:7s} {name:50s} {fmt(onset):>9s} {fmt(verdict and verdict.t):>11s} {fmt(latency):>11s}  '
                  f'{verdict.reason if verdict else "no fall detected"}')


if __name__ == '__main__':
    main()
