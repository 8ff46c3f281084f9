"""The simulated robot hardware (ROS-free): PyBullet + motor, battery, sensor, claw and world models.

``SimCore.step(duties)`` advances one control period (``control_dt``, several ``physics_dt``
PyBullet steps) with one PWM duty per channel (``CHANNELS`` order), and ``SimCore`` then exposes
what the motor boards and the other sensors see. The node (``sim_node.py``) is glue over this.

How the DC motor reaches PyBullet: per control period each channel's torque-speed line
``tau = tau0 - b*w`` (``motor.line``) is realised by PyBullet's implicit velocity motor, target
velocity ``tau0 / b`` (the no-load speed), velocity gain ``kd = b * physics_dt / m_eff`` (capped at
1) where ``m_eff = 1 / (M^-1)_ii`` is the joint's effective inertia from the mass matrix, and a
force limit above any torque the motor can make. The solver then applies
``m_eff * kd / dt * (w_target - w) = tau0 - b*w``, implicitly, so the stiff back-EMF braking of a
light claw stays stable at 1 ms. Nothing runs in Python between the physics steps of a period.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import os
import pathlib

import numpy as np
import pybullet as pb

from kamanbare_description import model
from kamanbare_description.names import CHANNELS

from . import motor, worlds
from .battery import Battery, BatteryParams
from .claw import ClawGrip, ClawParams, GripState, grip_load, load_ratio
from .environment import EnvField, EnvParams
from .sensors import MicroSwitches, Potentiometers

GRAVITY = 9.81
START_OPEN = 0.8   # rad: claw angle of a start on a wall, trunk or slope, unless the claw starts gripping


@dataclass
class SimParams:
    physics_dt: float = 0.001
    control_dt: float = 0.005
    solver_iterations: int = 20      # PyBullet's default is 50: see README (cost vs accuracy)
    gui: bool = False
    seed: int = 0
    world: worlds.WorldParams = field(default_factory=worlds.WorldParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    battery_charge: float = 1.0
    claw: ClawParams = field(default_factory=ClawParams)
    env: EnvParams = field(default_factory=EnvParams)
    pot_noise: float = 0.002
    adc_bits: int = 12
    switch_tolerance: float = 0.01
    start_gripped: bool = True       # wall/tree: start with the claws closed on the bark
    imu_gyro_noise: float = 0.002    # rad/s
    imu_accel_noise: float = 0.02    # m/s^2


def parse_command(names, efforts, channels=CHANNELS):
    """Validate a PWM command. Returns (duty array in ``channels`` order, None) or (None, reason).

    Every channel must appear exactly once, with one finite duty in [-1, 1] each; otherwise the
    whole command is rejected (never partly applied).
    """
    names = list(names)
    if names == list(channels) and len(efforts) == len(channels):
        # the usual command (every channel in order): checked at once; any bad value goes the long way
        try:
            d = np.array(efforts, dtype=float)
        except (TypeError, ValueError):
            d = None
        if d is not None and d.shape == (len(channels),) and np.all(np.abs(d) <= 1.0):   # False for NaN too
            return d, None
    efforts = list(efforts)
    if len(names) != len(efforts):
        return None, f'length mismatch: {len(names)} names, {len(efforts)} efforts'
    index = {n: i for i, n in enumerate(channels)}
    unknown = [n for n in names if n not in index]
    if unknown:
        return None, f'unknown channel name(s): {", ".join(map(str, unknown[:4]))}'
    if len(set(names)) != len(names):
        return None, 'duplicate channel names'
    if len(names) != len(channels):
        missing = [n for n in channels if n not in set(names)]
        return None, f'missing channel(s): {", ".join(missing[:4])}'
    duty = np.empty(len(channels))
    for n, e in zip(names, efforts):
        v = float(e)
        if not math.isfinite(v):
            return None, f'{n}: duty is {v}'
        if abs(v) > 1.0:
            return None, f'{n}: duty {v:.4g} outside [-1, 1]'
        duty[index[n]] = v
    return duty, None


class SimCore:
    def __init__(self, urdf_path, params: SimParams | None = None):
        params = params if params is not None else SimParams()
        self.p = params
        ratio = params.control_dt / params.physics_dt
        if params.physics_dt <= 0 or abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(f'control period {params.control_dt} s must be a whole multiple of the physics step '
                             f'{params.physics_dt} s')
        self.substeps = int(round(ratio))
        path = pathlib.Path(urdf_path)
        if not path.is_file():
            raise FileNotFoundError(f'URDF not found: {path}')
        worlds.validate(params.world)
        if params.gui and not os.environ.get('DISPLAY'):
            # PyBullet's GUI calls exit(1) itself when it finds no X server: say why first
            raise RuntimeError('gui: true needs an X display (DISPLAY is not set); use gui: false')
        self.client = pb.connect(pb.GUI if params.gui else pb.DIRECT)
        if self.client < 0:
            raise RuntimeError('cannot connect to PyBullet' + (' GUI (is there a display?)' if params.gui else ''))
        c = self.client
        pb.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        pb.setTimeStep(params.physics_dt, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSolverIterations=int(params.solver_iterations), physicsClientId=c)
        self.world = worlds.build(c, params.world, model.standing_height(), model.pad_height())
        self.robot = pb.loadURDF(str(path), self.world.base_pos, self.world.base_orn,
                                 flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        n = pb.getNumJoints(self.robot, physicsClientId=c)
        info = [pb.getJointInfo(self.robot, i, physicsClientId=c) for i in range(n)]
        by_name = {i[1].decode(): i for i in info}
        missing = [ch for ch in CHANNELS if ch not in by_name]
        if missing:
            raise ValueError(f'URDF {path} lacks joints {missing}')
        self.joint_ids = [by_name[ch][0] for ch in CHANNELS]
        self.lower = np.array([by_name[ch][8] for ch in CHANNELS])
        self.upper = np.array([by_name[ch][9] for ch in CHANNELS])
        self.is_claw = np.array([ch.startswith('claw') for ch in CHANNELS])
        self.claw_idx = [i for i, ch in enumerate(CHANNELS) if ch.startswith('claw')]
        # the canela link of each claw's leg carries the foot sphere: the claw's parent link
        self.foot_link = [by_name[CHANNELS[i]][16] for i in self.claw_idx]
        self.revolute = [i[0] for i in info if i[2] != pb.JOINT_FIXED]
        self.dof_of = {j: k for k, j in enumerate(self.revolute)}
        mp = [motor.CLAW_MOTOR if cl else motor.JOINT_MOTOR for cl in self.is_claw]
        self.mparams = mp
        self.b = np.array([motor.damping(m) for m in mp])
        self.kt_n = np.array([m.kt * m.gear_ratio for m in mp])
        self.res = np.array([m.resistance for m in mp])
        self.tau_c = np.array([m.coulomb_friction for m in mp])
        self.drive_k = np.array([m.gear_ratio * m.efficiency * m.kt / m.resistance for m in mp])
        self.drop = np.array([m.hbridge_drop for m in mp])
        self.force_limit = np.array([3.0 * motor.drive_torque(14.0, m) for m in mp])
        for link in range(-1, n):
            pb.changeDynamics(self.robot, link, lateralFriction=max(params.world.ground_friction,
                                                                    params.world.bark_friction),
                              physicsClientId=c)
        rng = np.random.default_rng(params.seed)
        self.rng = rng
        self.pots = Potentiometers(len(CHANNELS), params.pot_noise, params.adc_bits, rng=rng)
        self.switches = MicroSwitches(self.lower, self.upper, params.switch_tolerance)
        self.battery = Battery(params.battery, params.battery_charge)
        self.env = EnvField(params.env, rng=rng)
        self.claws = [ClawGrip(params.claw) for _ in self.claw_idx]
        self.claw_link = [by_name[CHANNELS[i]][0] for i in self.claw_idx]   # a joint's child link has its index
        n_claws = len(self.claw_idx)
        self.grip_cid, self.anchor, self.anchor_local = [None] * n_claws, [None] * n_claws, [None] * n_claws
        self.grip_normal, self.grip_load, self.peak_ratio = [None] * n_claws, [None] * n_claws, [0.0] * n_claws
        self.grip_force = [[0.0, 0.0, 0.0] for _ in range(n_claws)]   # filtered force on each gripping foot
        self.row_cap = 2.0 * max(params.claw.shear_force, params.claw.pull_force)
        self.load_alpha = params.physics_dt / (params.claw.load_filter + params.physics_dt)
        self.t = 0.0
        self.ticks = 0
        self.duty = np.zeros(len(CHANNELS))
        self.applied_duty = np.zeros(len(CHANNELS))
        self.drive = np.zeros(len(CHANNELS))
        self.motor_current = np.zeros(len(CHANNELS))
        self.grip_events: list = []
        if self.world.surface != self.world.ground:
            self._settle_legs()
        self._read_state()
        self._prev_lin_vel = np.array(self.lin_vel)
        self.lin_acc_world = np.zeros(3)
        self._update_mass_matrix()
        if params.start_gripped and self.world.grippable and not params.world.start_on_ground:
            for k in range(len(self.claws)):
                self._start_grip(k)
            self._read_state()

    # --- set-up -------------------------------------------------------------------------------
    def _foot_distance(self, k: int, body: int, reach: float):
        pts = pb.getClosestPoints(self.robot, body, reach, linkIndexA=self.foot_link[k], physicsClientId=self.client)
        return min(pt[8] for pt in pts) if pts else None

    def _settle_legs(self):
        """Tree/wall/slope start: per leg, the elevation and knee (jk2, jk3) that put the foot on the
        surface: of the grid poses with the foot within 4 mm, the one nearest the zero pose, then the
        elevation refined until the foot pad rests on the surface (0.1 to 0.5 mm clear)."""
        body = self.world.surface
        c = self.client
        for k, ci in enumerate(self.claw_idx):
            # the claw open, its tip drawn in behind the pad (it would stand out of it closed)
            pb.resetJointState(self.robot, self.joint_ids[ci], START_OPEN, physicsClientId=c)
            j2, j3 = self.joint_ids[ci - 2], self.joint_ids[ci - 1]
            touching, nearest = [], None
            grid2 = np.linspace(self.lower[ci - 2], self.upper[ci - 2], 37)
            for q3 in np.linspace(self.lower[ci - 1], self.upper[ci - 1], 23):
                pb.resetJointState(self.robot, j3, q3, physicsClientId=c)
                for q2 in grid2:
                    pb.resetJointState(self.robot, j2, q2, physicsClientId=c)
                    d = self._foot_distance(k, body, 0.5)
                    if d is None or d < 0.0005:
                        continue
                    if d <= 0.004:
                        touching.append((abs(q2) + abs(q3), q2, q3))
                    if nearest is None or d < nearest[0]:
                        nearest = (d, q2, q3)
            best = min(touching)[1:] if touching else (nearest[1:] if nearest else (0.0, 0.0))
            pb.resetJointState(self.robot, j3, best[1], physicsClientId=c)
            q2, span = best[0], float(grid2[1] - grid2[0])
            for _ in range(3):   # refine: the clearance nearest 0.3 mm (never into the surface)
                cands = []
                for q in np.linspace(q2 - span, q2 + span, 21):
                    q = float(np.clip(q, self.lower[ci - 2], self.upper[ci - 2]))
                    pb.resetJointState(self.robot, j2, q, physicsClientId=c)
                    d = self._foot_distance(k, body, 0.5)
                    if d is not None and d >= 0.0001:
                        cands.append((abs(d - 0.0003), q))
                if cands:
                    q2 = min(cands)[1]
                span /= 10.0
            pb.resetJointState(self.robot, j2, q2, physicsClientId=c)

    def _update_mass_matrix(self):
        q = [pb.getJointState(self.robot, j, physicsClientId=self.client)[0] for j in self.revolute]
        m = np.array(pb.calculateMassMatrix(self.robot, q, physicsClientId=self.client))
        minv = np.linalg.inv(m)
        off = m.shape[0] - len(self.revolute)  # 6 base dofs first for a floating base
        self.minv_diag = np.array([minv[off + self.dof_of[j], off + self.dof_of[j]] for j in self.joint_ids])

    # --- claws --------------------------------------------------------------------------------
    def _finger_contact(self, k: int, tolerance: float):
        """The claw tip's nearest point on grippable bark within ``tolerance``: (distance, point on the
        bark, outward normal there, point on the tip), all world frame; None when no bark is that near."""
        best = None
        for body in self.world.grippable:
            for pt in pb.getClosestPoints(self.robot, body, tolerance, linkIndexA=self.claw_link[k],
                                          physicsClientId=self.client):
                if best is None or pt[8] < best[0]:
                    best = (pt[8], pt[6], pt[7], pt[5])
        return best

    def _grip_contact(self, k: int):
        """The contact a closing claw grips: on bark, not on a missing patch; else None."""
        con = self._finger_contact(k, self.p.claw.reach)
        if con is None or worlds.patch_missing(self.p.world, con[1]):
            return None  # nothing to catch (or a missing support point): the claw closes fully
        return con

    def _start_grip(self, k: int):
        """Start gripped: close the claw from open until its tip touches the bark, and grip there. The
        robot is placed with its claws in bark: the patches under the start grips count as present."""
        ci = self.claw_idx[k]
        for q in np.linspace(START_OPEN, self.p.claw.closed_angle + 0.01, 120):
            pb.resetJointState(self.robot, self.joint_ids[ci], float(q), physicsClientId=self.client)
            con = self._finger_contact(k, self.p.claw.reach)
            if con is not None:
                self.claws[k].state = GripState.GRIPPING
                self._attach(k, con)
                return
        pb.resetJointState(self.robot, self.joint_ids[ci], START_OPEN, physicsClientId=self.client)

    def _try_grip(self, k: int):
        ci = self.claw_idx[k]
        con = self._grip_contact(k)
        if self.claws[k].update(self.q[ci], self.drive[ci], None if con is None else con[0]) == 'grip':
            self._attach(k, con)

    def _link_point(self, k: int, local) -> np.ndarray:
        """World position of a point given in the foot link's centre-of-mass frame."""
        st = pb.getLinkState(self.robot, self.foot_link[k], computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(pb.multiplyTransforms(st[0], st[1], local, (0, 0, 0, 1))[0])

    def _attach(self, k: int, contact):
        """Pin the claw's tip to the bark where it touches: a point constraint holding the tip's contact
        point (in the foot link's centre-of-mass frame: PyBullet's constraint frame) where it is, within
        ``reach`` of the bark, so the grip starts with no pull and no gap. While it grips, the foot's
        (pad, shin, claw) contacts with that bark are off: the constraint is the whole force between
        foot and bark, a push onto the bark included, so the pad's compression and the hook's tension
        cannot pull against each other inside one foot. The claw joint is locked (the finger rigid on
        the foot)."""
        _, on_bark, normal, on_tip = contact
        c = self.client
        st = pb.getLinkState(self.robot, self.foot_link[k], computeForwardKinematics=True, physicsClientId=c)
        inv_pos, inv_orn = pb.invertTransform(st[0], st[1])
        local = pb.multiplyTransforms(inv_pos, inv_orn, on_tip, (0, 0, 0, 1))[0]
        cid = pb.createConstraint(self.robot, self.foot_link[k], -1, -1, pb.JOINT_POINT2POINT, (0, 0, 0),
                                  local, tuple(on_tip), physicsClientId=c)
        # the solver's per-axis cap sits above the grip's limits, so a load beyond them shows in the
        # measured force (and lets go) instead of being clipped silently
        pb.changeConstraint(cid, maxForce=self.row_cap, physicsClientId=c)
        for body in self.world.grippable:
            for link in (self.foot_link[k], self.claw_link[k]):
                pb.setCollisionFilterPair(self.robot, body, link, -1, 0, physicsClientId=c)
        n = np.asarray(normal, float)
        self.grip_cid[k], self.anchor[k] = cid, np.array(on_tip, float)
        self.anchor_local[k], self.grip_normal[k] = local, tuple(n / max(np.linalg.norm(n), 1e-12))
        self.grip_load[k] = (0.0, 0.0)
        self.grip_force[k] = [0.0, 0.0, 0.0]
        self.peak_ratio[k] = 0.0
        # the bark in the claw stops it where it is: lock the joint there by its limits (a position-level
        # constraint; a velocity motor alone drifts when the solver shares it with the foot's anchor)
        ci = self.claw_idx[k]
        q = float(pb.getJointState(self.robot, self.joint_ids[ci], physicsClientId=c)[0])
        pb.changeDynamics(self.robot, self.joint_ids[ci], jointLowerLimit=q, jointUpperLimit=q + 1e-4,
                          physicsClientId=c)
        self.grip_events.append((self.t, CHANNELS[self.claw_idx[k]], 'grip'))

    def _detach(self, k: int, why: str):
        if self.grip_cid[k] is not None:
            pb.removeConstraint(self.grip_cid[k], physicsClientId=self.client)
            for body in self.world.grippable:
                for link in (self.foot_link[k], self.claw_link[k]):
                    pb.setCollisionFilterPair(self.robot, body, link, -1, 1, physicsClientId=self.client)
        ci = self.claw_idx[k]
        pb.changeDynamics(self.robot, self.joint_ids[ci], jointLowerLimit=float(self.lower[ci]),
                          jointUpperLimit=float(self.upper[ci]), physicsClientId=self.client)
        self.grip_cid[k], self.anchor[k], self.anchor_local[k], self.grip_normal[k] = None, None, None, None
        self.grip_load[k] = None
        self.grip_events.append((self.t, CHANNELS[self.claw_idx[k]], why))

    def _measure_grips(self, gripping):
        """After a physics step: each grip's force on the foot (PyBullet's constraint state), smoothed by a
        first-order filter of time constant ``load_filter`` (single-step solver impulses move no hook in
        bark), as shear and pull-off; a grip beyond its limit surface lets go at once (a slip)."""
        p = self.p.claw
        a = self.load_alpha
        for k in gripping:
            cid = self.grip_cid[k]
            if cid is None:
                continue
            fx, fy, fz = pb.getConstraintState(cid, physicsClientId=self.client)   # the force on the world
            f = self.grip_force[k]
            f[0] += a * (-fx - f[0])
            f[1] += a * (-fy - f[1])
            f[2] += a * (-fz - f[2])
            shear, pull = grip_load(f, self.grip_normal[k])
            self.grip_load[k] = (shear, pull)
            r = load_ratio(shear, pull, p)
            if r > self.peak_ratio[k]:
                self.peak_ratio[k] = r
            if r > 1.0:
                ci = self.claw_idx[k]
                if self.claws[k].update(self.q[ci], self.drive[ci], None, 0.0, overloaded=True) == 'slip':
                    self._detach(k, 'slip')

    def _update_claws(self):
        for k, ci in enumerate(self.claw_idx):
            cl = self.claws[k]
            if cl.state == GripState.GRIPPING:
                sep = float(np.linalg.norm(self._link_point(k, self.anchor_local[k]) - self.anchor[k]))
                ev = cl.update(self.q[ci], self.drive[ci], None, sep)
                if ev:
                    self._detach(k, ev)
            elif cl.state == GripState.SLIPPED:
                cl.update(self.q[ci], self.drive[ci])
            elif cl.wants_surface(self.q[ci], self.drive[ci]) and self.world.grippable:
                self._try_grip(k)

    def grip_loads(self) -> list:
        """Per claw, the grip's last measured (shear, pull-off) force [N], or None when it is not gripping."""
        return list(self.grip_load)

    def gripping(self) -> list:
        return [c.state == GripState.GRIPPING for c in self.claws]

    # --- stepping -----------------------------------------------------------------------------
    def _read_state(self):
        c = self.client
        js = pb.getJointStates(self.robot, self.joint_ids, physicsClientId=c)
        self.q = np.array([s[0] for s in js])
        self.w = np.array([s[1] for s in js])
        pos, orn = pb.getBasePositionAndOrientation(self.robot, physicsClientId=c)
        lin, ang = pb.getBaseVelocity(self.robot, physicsClientId=c)
        self.base_pos, self.base_orn, self.lin_vel, self.ang_vel = pos, orn, lin, ang

    def step(self, duty=None):
        """Advance one control period with these PWM duties (CHANNELS order; None = keep the last)."""
        if duty is not None:
            d = np.asarray(duty, float)
            if d.shape != (len(CHANNELS),) or not np.all(np.isfinite(d)):
                raise ValueError('duty must be a finite array with one value per channel')
            self.duty = np.clip(d, -1.0, 1.0)
        sw = self.switches.state(self.q)
        d = MicroSwitches.gate(self.duty, sw)
        vb = self.battery.voltage
        volt = d * np.maximum(vb - self.drop, 0.0)
        t = self.drive_k * volt
        tau0 = np.sign(t) * np.maximum(np.abs(t) - self.tau_c, 0.0)
        self.drive = tau0   # what the claw logic sees: a claw closes (< 0) or opens (> 0) only when driven
        target = tau0 / self.b
        kd = np.minimum(1.0, self.b * self.p.physics_dt * self.minv_diag)
        # the most the motor resists with: its line at this speed, |tau0| + b*|w|, plus the gearbox's
        # friction. In a free chain the implicit motor never reaches it; in a closed chain (feet pinned
        # by their claws) the solver would otherwise let a velocity motor push with any torque up to
        # its force limit, whatever the duty
        force = np.minimum(self.force_limit, np.abs(tau0) + self.b * np.abs(self.w) + self.tau_c)
        for k, ci in enumerate(self.claw_idx):
            if self.claws[k].state == GripState.GRIPPING:  # the bark in the claw stops it
                target[ci], kd[ci] = 0.0, 1.0
        pb.setJointMotorControlArray(self.robot, self.joint_ids, pb.VELOCITY_CONTROL, targetVelocities=target.tolist(),
                                     forces=force.tolist(), velocityGains=kd.tolist(), physicsClientId=self.client)
        gripping = [k for k, cid in enumerate(self.grip_cid) if cid is not None]
        for _ in range(self.substeps):
            pb.stepSimulation(physicsClientId=self.client)
            if gripping:
                self._measure_grips(gripping)
        self.applied_duty = d
        self._read_state()
        dt = self.p.control_dt
        lv = np.array(self.lin_vel)
        self.lin_acc_world = (lv - self._prev_lin_vel) / dt
        self._prev_lin_vel = lv
        w = self.w.copy()
        for k, ci in enumerate(self.claw_idx):
            if self.claws[k].state == GripState.GRIPPING:
                w[ci] = 0.0
        self.motor_current = (volt - self.kt_n * w) / self.res
        self.battery.step(float(np.sum(d * self.motor_current)), dt)
        self._update_claws()
        self.t += dt
        self.ticks += 1
        if self.ticks % 10 == 0:     # the effective inertias change slowly with the posture
            self._update_mass_matrix()

    # --- what the sensors see -----------------------------------------------------------------
    def potentiometers(self) -> np.ndarray:
        return self.pots.read(self.q)

    def switch_states(self) -> np.ndarray:
        return self.switches.state(self.q)

    def imu(self):
        """(orientation xyzw, angular velocity in the body frame, specific force in the body frame)."""
        r = np.array(pb.getMatrixFromQuaternion(self.base_orn)).reshape(3, 3)
        gyro = r.T @ np.array(self.ang_vel) + self.rng.normal(0, self.p.imu_gyro_noise, 3)
        acc = r.T @ (self.lin_acc_world + np.array([0, 0, GRAVITY])) + self.rng.normal(0, self.p.imu_accel_noise, 3)
        return self.base_orn, gyro, acc

    def rot_matrix(self):
        return pb.getMatrixFromQuaternion(self.base_orn)

    def height(self) -> float:
        return float(self.base_pos[2])

    def environment(self):
        return self.env.sample(self.height(), self.t)

    def close(self):
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None
