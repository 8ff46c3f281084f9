"""The ``sim`` node: ROS 2 glue over ``SimCore`` (PyBullet standing in for the robot's hardware).

Topics (relative names resolve under the robot namespace; see docs/interfaces.md):

* in  ``motor_commands`` (sensor_msgs/JointState): ``effort`` = PWM duty in [-1, 1] per channel
  by ``name`` (all 16 channels, any order); ``header.stamp`` = the tick it answers.
* out ``hardware/frame`` every control period: the tick's sensor frame
  (``kamanbare_general_control.sensor_frame``: kamanbare_interfaces/SensorFrame, the 16 channels'
  potentiometer readings and end switches, the tick's IMU and the last battery reading), published
  first;
  ``/clock`` at ``clock_rate``; ``hardware/potentiometers`` and ``hardware/switches`` at
  ``sensor_topics_rate`` (for users and tools; the controllers read the frame); ``imu`` at
  ``imu_rate`` (default every tick);
  ``ground_truth/odom`` at ``ground_truth_rate``; ``battery`` and ``ground_truth/claws`` at
  ``battery_rate``; ``env/*`` at ``env_rate``; ``/diagnostics`` every ``diagnostics_period``
  (wall clock) and at once after a lockstep timeout or a rejected command; ``robot_description``
  once, transient local.

Lockstep: tick k has sim time t_k. Until the first valid command arrives the sim holds t = 0
(``wait_for_first_command``), offering that frame again every 0.5 s, so start-up order and
discovery time do not change the run. The sim publishes the frame stamped t_k, then advances to
t_k+1 only when a valid command with ``header.stamp >= t_k`` has arrived. If none arrives within
``lockstep_timeout`` seconds (wall clock) it advances anyway with every duty at 0 (a motor board
whose host went quiet stops its motors), counts the timeout and reports it (log + /diagnostics
WARN). With ``lockstep: false`` it applies the latest valid command at every tick.
``real_time_factor`` 0 runs as fast as possible, 1.0 paces sim time to the wall clock.

Bad commands (length mismatch, unknown, duplicate or missing names, NaN/inf, |duty| > 1) are
rejected whole: never applied, not an answer to the tick, counted and reported with the reason;
the cheap checks come first (oversized, then in lockstep a stamp older than the current tick:
stale, dropped unparsed), so a flood of junk costs little and never ends the hold at t = 0. More
than one publisher on motor_commands is reported (``sim: inputs``).
"""

from __future__ import annotations

import math
import pathlib
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Illuminance, Imu, JointState, RelativeHumidity, Temperature
from std_msgs.msg import String

from kamanbare_common import diagnostics as diag
from kamanbare_common.node import run_node
from kamanbare_common.params import ParameterError, declare
from kamanbare_common.qos import latched as latched_qos
from kamanbare_common.qos import reliable as reliable_qos
from kamanbare_common.stamps import to_msg as _stamp
from kamanbare_description import urdf_path
from kamanbare_description.state import OdometryParams
from kamanbare_general_control.input_guard import guard_node, oversized
from kamanbare_general_control.sensor_frame import TOPIC as FRAME_TOPIC
from kamanbare_general_control.sensor_frame import FrameMsg, fill_frame, new_frame
from kamanbare_interfaces.msg import ClawState, ClawStates, SwitchStates

from . import worlds
from .battery import BatteryParams
from .claw import PULL_SHEAR_RATIO, ClawParams, GripState
from .core import CHANNELS, SimCore, SimParams, parse_command
from .environment import EnvParams

assert [int(GripState.FREE), int(GripState.GRIPPING), int(GripState.SLIPPED)] == [
    ClawState.FREE, ClawState.GRIPPING, ClawState.SLIPPED], 'the claw model and ClawState disagree'
LOCKSTEP_WAIT = 0.02     # s: executor wait per spin while a lockstep tick waits (not paced)
RTF_MIN = 0.01           # slowest pace: 1 s of sim time in 100 s of wall time (0 = free running)


def find_urdf(explicit: str = '') -> pathlib.Path:
    """The URDF to load: the parameter, else kamanbare_description's installed one (ament index)."""
    return pathlib.Path(explicit) if explicit else urdf_path()


class SimNode(Node):
    def __init__(self):
        super().__init__('sim')
        self.guard = guard_node(self)     # a callback error never ends the node; sources reported
        if self.get_parameter('use_sim_time').value:
            # the sim is the clock master: on its own /clock it would wait for itself
            self.get_logger().warn('use_sim_time: true ignored: the sim publishes /clock and runs on the wall clock')
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
        P = self._param
        gui = P('gui', False, 'PyBullet GUI window instead of DIRECT')
        physics_dt = P('physics_dt', 0.001, 'physics step [s]', (1e-4, 0.01))
        control = P('control_period', 0.005, 'control period = /clock and sensor period [s]', (0.001, 0.1))
        iters = P('solver_iterations', 20, 'PyBullet constraint solver iterations', (1, 500))
        world = P('world', 'flat', 'world: ' + ' | '.join(worlds.WORLDS), choices=tuple(worlds.WORLDS))
        slope = P('slope_angle', 0.0, 'slope world: angle [deg], uphill towards +x', (-90.0, 90.0))
        slope_bark = P('slope_bark', False, 'slope world: covered in bark, so the claws can grip it')
        radius = P('tree_radius', 0.25, 'tree world: trunk radius [m]', (0.03, 5.0))
        height = P('start_height', 0.5, 'wall/tree worlds: start height of the body [m]', (0.2, 15.0))
        missing = P('missing_fraction', 0.0, 'wall/tree: fraction of bark patches a claw cannot grip', (0.0, 1.0))
        patch_seed = P('patch_seed', 0, 'wall/tree: which bark patches are missing', (0, 2 ** 31 - 1))
        gf = P('ground_friction', 0.8, 'lateral friction of ground and slope', (0.0, 3.0))
        bf = P('bark_friction', 1.0, 'lateral friction of bark (wall, trunk)', (0.0, 3.0))
        self.lockstep = P('lockstep', True, 'advance a tick only when its motor command has arrived')
        self.wait_first = P('wait_for_first_command', True,
                            'lockstep: hold t=0 (no timeout) until the first valid motor_commands arrives')
        self.timeout = P('lockstep_timeout', 1.0, 'wall seconds to wait for a tick command', (0.001, 3600.0),
                         dynamic=True)
        self.rtf = P('real_time_factor', 1.0, f'0 = as fast as possible, 1 = wall clock pace; otherwise at least '
                     f'{RTF_MIN:g} (slower is a frozen sim)', (0.0, 1000.0), dynamic=True)
        if 0.0 < self.rtf < RTF_MIN:
            raise ParameterError('real_time_factor', f'{self.rtf:g}: 0 (free running) or at least {RTF_MIN:g}')
        urdf = P('urdf_path', '', 'URDF file (empty: the installed kamanbare_description URDF)')
        seed = P('seed', 0, 'seed of every noise source', (0, 2 ** 31 - 1))
        pot_noise = P('pot_noise', 0.002, 'potentiometer noise standard deviation [rad]', (0.0, 0.2))
        adc_bits = P('adc_bits', 12, 'potentiometer ADC resolution [bits]', (4, 16))
        charge = P('battery_charge', 1.0, 'initial state of charge 0..1', (0.0, 1.0))
        capacity = P('battery_capacity', 2.2, 'battery capacity [Ah]', (0.001, 100.0))
        shear = P('claw_shear_force', ClawParams.shear_force,
                  'most force along the bark (shear) a claw grip holds before it slips [N]', (0.1, 1000.0))
        pull = P('claw_pull_force', ClawParams.pull_force,
                 'most force pulling a foot off the bark (along the outward normal) a claw grip holds [N]',
                 (0.1, 1000.0))
        hold = P('claw_hold_force', 0.0, 'former single claw limit, an alias: > 0 sets claw_shear_force to it '
                 f'and claw_pull_force to {PULL_SHEAR_RATIO:.3g} times it, each where left at its default [N]; '
                 '0 = unused', (0.0, 1000.0))
        reach = P('claw_reach', ClawParams.reach,
                  'contact tolerance: claw tip to bark distance at which a closing claw grips [m]', (0.0, 0.005))
        gripped = P('start_gripped', True, 'wall/tree worlds: start with the claws gripping the bark')
        on_ground = P('start_on_ground', False,
                      'wall/tree/slope worlds: start standing on the ground in front of the surface, claws free')
        distance = P('start_distance', 0.10,
                     'start_on_ground: gap from the body front face to the wall/trunk/slope foot [m]', (0.0, 10.0))
        hour = P('start_hour', 10.0, 'time of day at sim time 0 [h]', (0.0, 24.0))
        self.battery_every = self._every(P('battery_rate', 10.0, 'battery and claw state rate [Hz]', (0.1, 1000.0)),
                                         control)
        self.env_every = self._every(P('env_rate', 2.0, 'environment sensors rate [Hz]', (0.1, 1000.0)), control)
        self.odom_every = self._every(P('ground_truth_rate', 50.0, 'ground_truth/odom rate [Hz]', (0.1, 1000.0)),
                                      control)
        self.sensor_every = self._every(P('sensor_topics_rate', 20.0,
                                          'hardware/potentiometers and hardware/switches rate [Hz] (the '
                                          'controllers read hardware/frame, every tick)', (0.1, 10000.0)), control)
        self.imu_every = self._every(P('imu_rate', 1000.0, 'imu rate [Hz] (at most once per control tick; '
                                       "Mission Control's fall detection averages it)", (0.1, 10000.0)), control)
        self.clock_every = self._every(P('clock_rate', 1000.0, '/clock rate [Hz] (at most one per control tick)',
                                         (0.1, 10000.0)), control)
        self.diag_period = P('diagnostics_period', 1.0, '/diagnostics period [wall s]', (0.05, 60.0))
        self.add_on_set_parameters_callback(self._on_params)

        path = find_urdf(urdf)
        params = SimParams(physics_dt=physics_dt, control_dt=control, solver_iterations=iters, gui=gui, seed=seed,
                           world=worlds.WorldParams(name=world, slope_angle=slope, slope_bark=slope_bark,
                                                    tree_radius=radius,
                                                    start_height=height, ground_friction=gf, bark_friction=bf,
                                                    missing_fraction=missing, patch_seed=patch_seed,
                                                    start_on_ground=on_ground, start_distance=distance),
                           battery=BatteryParams(capacity_ah=capacity), battery_charge=charge,
                           claw=ClawParams(shear_force=shear, pull_force=pull, hold_force=hold, reach=reach),
                           env=EnvParams(start_hour=hour),
                           pot_noise=pot_noise, adc_bits=adc_bits, start_gripped=gripped)
        self.core = SimCore(path, params)   # raises with a clear message on a bad URDF/world
        # ground_truth/claws' "closed": at or below the opening at which a leg supports the body
        self.claw_closed_rad = OdometryParams().claw_support_max_rad
        self.control_dt = control

        # depth 100: a reliable writer keeps only its last `depth` messages for a slow reader (a
        # recorder taking messages in batches); at several times real time 10 were overrun
        reliable = reliable_qos(100)
        latched = latched_qos(1)
        # no QoS-event handlers on the publishers: each would be one more waitable in every
        # executor wait (they cost more than the publishing itself); subscribers report mismatches
        quiet = PublisherEventCallbacks(use_default_callbacks=False)

        def pub(t, topic, qos=reliable):
            return self.create_publisher(t, topic, qos, event_callbacks=quiet)

        self.pub_clock = pub(Clock, '/clock')
        self.pub_frame = pub(FrameMsg, FRAME_TOPIC)
        self.pub_pots = pub(JointState, 'hardware/potentiometers')
        self.pub_sw = pub(SwitchStates, 'hardware/switches')
        self.pub_imu = pub(Imu, 'imu')
        self.pub_odom = pub(Odometry, 'ground_truth/odom')
        self.pub_claws = pub(ClawStates, 'ground_truth/claws')
        self.pub_batt = pub(BatteryState, 'battery')
        self.pub_temp = pub(Temperature, 'env/temperature')
        self.pub_hum = pub(RelativeHumidity, 'env/humidity')
        self.pub_lux = pub(Illuminance, 'env/illuminance')
        self.pub_diag = pub(DiagnosticArray, '/diagnostics')
        self.pub_desc = pub(String, 'robot_description', latched)
        self.pub_desc.publish(String(data=path.read_text()))
        # keep all: the tick waits for this one command; a flood from another publisher must not push it out
        self.create_subscription(JointState, 'motor_commands', self._on_command, reliable_qos(100, keep_all=True))

        self.pending = None          # duties answering the current tick
        self.first_seen = False      # a valid command has arrived (the controller is up)
        self.last_republish = 0.0
        self.latest = np.zeros(len(CHANNELS))
        self.accepted = self.rejected = self.stale = self.timeouts = 0
        self.last_reject = ''
        self.events_since_diag = False
        self.wall_start = time.monotonic()
        self.tick_wall = self.wall_start
        self.next_due = self.wall_start
        self.last_diag = 0.0
        self.diag_ticks, self.diag_wall = 0, self.wall_start
        self.measured_rtf = 0.0
        self.last_spin = 0.0
        self._make_messages()
        self.m_batt = self._battery_msg(_stamp(self.core.t))   # the frame carries the last battery reading
        self._publish_tick()
        self._publish_slow(force=True)
        self.create_timer(self.diag_period, self._diag_timer, clock=self.steady)
        self.get_logger().info(
            f'sim ready: world {world}, URDF {path}, physics {physics_dt * 1e3:g} ms, control {control * 1e3:g} ms, '
            f'lockstep {self.lockstep} (timeout {self.timeout:g} s), real_time_factor {self.rtf:g}')

    # --- parameters ---------------------------------------------------------------------------
    def _param(self, name, default, description, rng=None, dynamic=False, choices=None):
        lo, hi = rng if rng is not None else (None, None)
        return declare(self, name, default, description, lo, hi, step=1 if isinstance(default, int) else 0,
                       dynamic=dynamic, choices=choices)

    @staticmethod
    def _every(rate: float, control: float) -> int:
        return max(1, int(round(1.0 / (rate * control))))

    def _on_params(self, params):
        for p in params:
            if p.name == 'real_time_factor' and 0.0 < float(p.value) < RTF_MIN:
                return SetParametersResult(successful=False, reason=(
                    f'real_time_factor {float(p.value):g}: 0 (free running) or at least {RTF_MIN:g} (below it '
                    f'one control period of {self.control_dt:g} s would take over {self.control_dt / RTF_MIN:g} s)'))
        for p in params:
            if p.name == 'real_time_factor':
                self.rtf = float(p.value)
                self.next_due = time.monotonic()
            elif p.name == 'lockstep_timeout':
                self.timeout = float(p.value)
        return SetParametersResult(successful=True)

    # --- commands -----------------------------------------------------------------------------
    def _on_command(self, msg: JointState):
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        too_big = oversized(msg)
        if too_big is None and self.lockstep and stamp_ns < self._now_ns():
            self.stale += 1               # an answer to an earlier tick (or junk): never applied
            return
        duty, reason = parse_command(msg.name, msg.effort) if too_big is None else (None, too_big)
        if duty is None:
            self.rejected += 1
            self.last_reject = reason
            self.events_since_diag = True
            self.get_logger().warn(f'motor_commands rejected ({self.rejected} so far): {reason}',
                                   throttle_duration_sec=1.0)
            self._publish_diagnostics(urgent=True)
            return
        self.accepted += 1
        self.first_seen = True
        self.latest = duty
        if stamp_ns >= self._now_ns():
            self.pending = duty
        else:
            self.stale += 1

    def _now_ns(self) -> int:
        return int(round(self.core.t * 1e9))

    # --- the loop -----------------------------------------------------------------------------
    def wait_time(self) -> float:
        """How long the executor may block before ``poll`` has something to decide.

        Not paced, the answer is a constant (0.02 s in lockstep, 0 free running): rclpy's
        SingleThreadedExecutor rebuilds its wait set whenever spin_once gets another timeout,
        which cost more than a tick's work; the wall-clock deadlines (timeout, offering the start
        frame again) are then checked every 20 ms at the latest, which is precise enough for them."""
        if self.rtf <= 0:
            return LOCKSTEP_WAIT if self.lockstep else 0.0
        now = time.monotonic()
        waits = [self.diag_period]
        if self.lockstep and self.pending is None and self._holding_start():
            waits.append(self.last_republish + 0.5 - now)
        elif self.lockstep and self.pending is None:
            waits.append(self.tick_wall + self.timeout - now)
        elif self.rtf > 0:
            waits.append(self.next_due - now)
        else:
            return 0.0
        return min(max(min(waits), 0.0), 0.1)

    def needs_spin(self) -> bool:
        """Free running, the executor (commands, timers) runs every 20 ms of wall time, not every tick."""
        if self.lockstep or self.rtf > 0:
            return True
        now = time.monotonic()
        if now - self.last_spin >= 0.02:
            self.last_spin = now
            return True
        return False

    def _holding_start(self) -> bool:
        return self.wait_first and not self.first_seen

    def poll(self):
        now = time.monotonic()
        if self.rtf > 0 and now < self.next_due:
            return False                      # paced: not yet time for the next tick
        if self.lockstep:
            if self.pending is not None:
                duty = self.pending
            elif self._holding_start():
                # no controller yet: hold t=0 and offer its frame again for late joiners (same messages)
                if now - self.last_republish >= 0.5:
                    self.last_republish = now
                    for pub, msg in ((self.pub_clock, self.m_clock), (self.pub_frame, self.m_frame),
                                     (self.pub_sw, self.m_sw), (self.pub_pots, self.m_pots),
                                     (self.pub_imu, self.m_imu)):
                        pub.publish(msg)
                return False
            elif now - self.tick_wall >= self.timeout:
                self.timeouts += 1
                self.events_since_diag = True
                self.get_logger().warn(
                    f'lockstep timeout at t={self.core.t:.3f} s: no motor_commands for this tick within '
                    f'{self.timeout:g} s; advancing with all duties 0 ({self.timeouts} timeouts so far)',
                    throttle_duration_sec=1.0)
                duty = np.zeros(len(CHANNELS))
                self._publish_diagnostics(urgent=True)
            else:
                return False
        else:
            duty = self.latest
        if self.rtf > 0:
            self.next_due = max(self.next_due + self.control_dt / self.rtf, now - 0.05)
        self.core.step(duty)
        self.pending = None
        self.tick_wall = time.monotonic()
        self._publish_tick()
        self._publish_slow()
        return True

    # --- publishing ---------------------------------------------------------------------------
    def _make_messages(self):
        """Message objects reused at every tick (only their fields change)."""
        self.m_clock = Clock()
        self.m_frame = new_frame()
        self.m_pots = JointState(name=list(CHANNELS))
        self.m_sw = SwitchStates(name=list(CHANNELS))
        self.m_imu = Imu()
        self.m_imu.header.frame_id = 'imu_link'
        g2, a2 = self.core.p.imu_gyro_noise ** 2, self.core.p.imu_accel_noise ** 2
        self.m_imu.orientation_covariance = [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-6]
        self.m_imu.angular_velocity_covariance = [g2, 0.0, 0.0, 0.0, g2, 0.0, 0.0, 0.0, g2]
        self.m_imu.linear_acceleration_covariance = [a2, 0.0, 0.0, 0.0, a2, 0.0, 0.0, 0.0, a2]
        self.m_odom = Odometry()
        self.m_odom.header.frame_id = 'odom'
        self.m_odom.child_frame_id = 'base_link'

    def _publish_tick(self):
        """The tick's messages, the frame first: the controllers answer it while the rest goes out
        (the frame is the lockstep chain's critical path; /clock, the per-sensor topics and the
        imu are not on it)."""
        c = self.core
        t_ns = self._now_ns()
        first = c.ticks == 0
        pots = c.potentiometers()
        switches = c.switch_states()
        st = _stamp(c.t)
        imu = self._imu_msg(st)     # the last reading stays in m_imu (offered again while holding t = 0)
        self.pub_frame.publish(fill_frame(self.m_frame, t_ns, pots, switches, c.ticks, self.control_dt, imu,
                                          self.m_batt))
        if first or c.ticks % self.clock_every == 0:
            self.m_clock.clock = st
            self.pub_clock.publish(self.m_clock)
        if first or c.ticks % self.sensor_every == 0:
            sw = self.m_sw
            sw.header.stamp = st
            sw.state = [int(v) for v in switches]
            self.pub_sw.publish(sw)
            js = self.m_pots
            js.header.stamp = st
            js.position = self.m_frame.position
            self.pub_pots.publish(js)
        if first or c.ticks % self.imu_every == 0:
            self.pub_imu.publish(imu)
        self._publish_odom(st)

    def _imu_msg(self, st) -> Imu:
        """The tick's IMU reading, written into the one Imu message (published, and carried by the
        frame, at once: a subscriber gets its own copy)."""
        orn, gyro, acc = self.core.imu()
        imu = self.m_imu
        imu.header.stamp = st
        q = imu.orientation
        q.x, q.y, q.z, q.w = (float(v) for v in orn)
        av, la = imu.angular_velocity, imu.linear_acceleration
        av.x, av.y, av.z = (float(v) for v in gyro)
        la.x, la.y, la.z = (float(v) for v in acc)
        return imu

    def _publish_odom(self, st):
        c = self.core
        if c.ticks % self.odom_every == 0:
            od = self.m_odom
            od.header.stamp = st
            pp = od.pose.pose
            pp.position.x, pp.position.y, pp.position.z = (float(v) for v in c.base_pos)
            pp.orientation.x, pp.orientation.y, pp.orientation.z, pp.orientation.w = (float(v) for v in c.base_orn)
            r = np.array(c.rot_matrix()).reshape(3, 3)
            lin, ang = r.T @ np.array(c.lin_vel), r.T @ np.array(c.ang_vel)   # twist in base_link
            tw = od.twist.twist
            tw.linear.x, tw.linear.y, tw.linear.z = (float(v) for v in lin)
            tw.angular.x, tw.angular.y, tw.angular.z = (float(v) for v in ang)
            self.pub_odom.publish(od)

    def _battery_msg(self, st) -> BatteryState:
        """The battery reading now (a new message: the frames keep it until the next one)."""
        b = self.core.battery
        m = BatteryState()
        m.header.stamp = st
        m.header.frame_id = 'base_link'
        m.voltage = float(b.voltage)
        m.current = -float(b.current)           # negative: discharging (BatteryState convention)
        m.charge = float(b.soc * b.p.capacity_ah)
        m.capacity = m.design_capacity = float(b.p.capacity_ah)
        m.percentage = float(b.soc)
        m.temperature = math.nan
        m.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
        m.power_supply_health = (BatteryState.POWER_SUPPLY_HEALTH_DEAD if b.empty
                                 else BatteryState.POWER_SUPPLY_HEALTH_GOOD)
        m.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LIPO
        m.present = True
        m.cell_voltage = [float(b.voltage / b.p.cells)] * b.p.cells
        m.cell_temperature = [math.nan] * b.p.cells
        m.location = 'body'
        return m

    def _publish_slow(self, force=False):
        c = self.core
        st = _stamp(c.t)
        if force or c.ticks % self.battery_every == 0 or c.grip_events:
            self.m_batt = self._battery_msg(st)
            self.pub_batt.publish(self.m_batt)
            cl = ClawStates()
            cl.header.stamp = st
            # grip: GripState FREE 0, GRIPPING 1, SLIPPED 2 = ClawState's; angle: the true claw angle [rad]
            cl.claws = [ClawState(name=CHANNELS[i], grip=int(g.state), angle=float(c.q[i]),
                                  closed=bool(c.q[i] <= self.claw_closed_rad))
                        for i, g in zip(c.claw_idx, c.claws)]
            self.pub_claws.publish(cl)
            c.grip_events.clear()
        if force or c.ticks % self.env_every == 0:
            temp, rh, lux = c.environment()
            ep = c.p.env
            t = Temperature(temperature=float(temp), variance=ep.temperature_noise ** 2)
            t.header.stamp, t.header.frame_id = st, 'base_link'
            h = RelativeHumidity(relative_humidity=float(rh), variance=ep.humidity_noise ** 2)
            h.header.stamp, h.header.frame_id = st, 'base_link'
            lx = Illuminance(illuminance=float(lux), variance=float((ep.illuminance_noise * lux) ** 2))
            lx.header.stamp, lx.header.frame_id = st, 'base_link'
            self.pub_temp.publish(t)
            self.pub_hum.publish(h)
            self.pub_lux.publish(lx)

    def _diag_timer(self):
        self._publish_diagnostics()

    def _publish_diagnostics(self, urgent=False):
        now = time.monotonic()
        if urgent and now - self.last_diag < 0.1:
            return
        writers = self.count_publishers('motor_commands')
        if writers > 1:          # a source check: actuators_control is the one publisher of the commands
            self.guard.reject('topic motor_commands', f'{writers} publishers (expected 1, actuators_control)')
        if now - self.diag_wall > 0:
            self.measured_rtf = (self.core.ticks - self.diag_ticks) * self.control_dt / (now - self.diag_wall)
        self.diag_ticks, self.diag_wall = self.core.ticks, now
        self.last_diag = now
        name = self.get_fully_qualified_name()
        hw = self.get_namespace()
        events = self.events_since_diag
        self.events_since_diag = False

        timed_out = events and self.timeouts > getattr(self, '_reported_timeouts', 0)
        self._reported_timeouts = self.timeouts
        lock = diag.status(f'{name}: lockstep', diag.WARN if timed_out else diag.OK,
                           (f'lockstep timeout: no motor_commands within {self.timeout:g} s '
                            f'({self.timeouts} timeouts)') if timed_out
                           else 'waiting for the first motor_commands' if self.lockstep and self._holding_start()
                           else 'running',
                           dict(sim_time=f'{self.core.t:.3f}', ticks=self.core.ticks, timeouts=self.timeouts,
                                lockstep=self.lockstep, real_time_factor=f'{self.measured_rtf:.2f}'), hw)
        rej = self.rejected > getattr(self, '_reported_rejected', 0)
        self._reported_rejected = self.rejected
        cmd = diag.status(f'{name}: motor_commands', diag.WARN if rej else diag.OK,
                          f'rejected: {self.last_reject}' if rej else 'ok',
                          dict(accepted=self.accepted, rejected=self.rejected, stale=self.stale,
                               last_reject=self.last_reject), hw)
        b = self.core.battery
        batt = diag.status(f'{name}: battery', diag.ERROR if b.empty else diag.WARN if b.low else diag.OK,
                           'empty' if b.empty else 'low' if b.low else 'ok',
                           dict(voltage=f'{b.voltage:.3f}', current=f'{b.current:.3f}', charge=f'{b.soc:.4f}'), hw)
        slips = sum(g.slips for g in self.core.claws)
        slipped = slips > getattr(self, '_reported_slips', 0)
        self._reported_slips = slips
        claws = diag.status(f'{name}: claws', diag.WARN if slipped else diag.OK,
                            f'a grip slipped ({slips} slips)' if slipped else 'ok',
                            [(CHANNELS[i], g.state.name) for i, g in zip(self.core.claw_idx, self.core.claws)]
                            + [('slips', slips)], hw)
        # sim time, like every other message of the graph
        self.pub_diag.publish(diag.array(_stamp(self.core.t), [lock, cmd, batt, claws]))

    def destroy_node(self):
        self.core.close()
        return super().destroy_node()


def _loop(node, executor, signals):
    """The sim's own loop: the executor only as often as the lockstep needs it, a tick per poll."""
    while rclpy.ok():
        if node.needs_spin():
            executor.spin_once(timeout_sec=node.wait_time())
        if not rclpy.ok():
            break
        node.poll()


def main(args=None):
    # a bad URDF or world (FileNotFoundError, ValueError), no X display for the GUI (RuntimeError): exit 2
    return run_node(SimNode, args, 'sim', loop=_loop, errors=(RuntimeError,))


if __name__ == '__main__':
    sys.exit(main())
