"""The General Control node: hosts the CPG and turns it into joint references.

Integrates the paper's Matsuoka network on ROS time (``use_sim_time`` aware: with sim time the
CPG advances exactly as far as /clock does) at ``control_rate`` and publishes, under the node's
namespace:

* ``joint_references`` (sensor_msgs/JointState): the 16 channels j11..claw4 (see ``legs``), every
  control tick;
* ``cpg/output`` (kamanbare_interfaces/CpgState): gait, running, per leg LEG1..LEG4 the output H_k
  and dH_k/dt, the oscillators' u1..u8 and v1..v8, at ``output_rate``;
* ``/diagnostics``: the CPG's status every ``diagnostics_period`` of ROS time (REP 107).

Two ways to tick. ``lockstep: false`` (default): a timer at ``control_rate`` on ROS time; joint
sensors from ``joint_states``, end switches from ``hardware/frame`` or ``hardware/switches``.
``lockstep: true``: each sensor frame of the sim (``hardware/frame``, stamped t_k) is one tick at
t_k: the controller observes the frame's potentiometers and switches with the velocity estimate
of ``joint_states`` of the previous tick (waiting for it, at most ``lockstep_timeout`` wall
seconds, then going on and reporting it), and publishes the references for t_k, which
actuators_control answers before the sim steps. Ticks then depend only on the frames, never on
timing; a frame offered again with the same stamp is answered with the same references.

Services (std_srvs/Trigger): ``cpg/start``, ``cpg/stop`` (hold the current outputs),
``cpg/reset`` (back to the chosen gait's phase pattern); ``mount`` (std_srvs/SetBool): true starts
the mount sequence (``mounting``: from the ground onto the bark in front; needs
``start_on_ground``), false stops it where it is (claws closed). Its progress and end are the
``<name>: mount`` status on /diagnostics (message ``mounted: ...`` once done; ERROR with the reason
when it stopped). Every CPG and mapping parameter is a declared parameter with a range; ``ros2
param set`` applies it live, keeping the network state so the outputs stay continuous; an invalid
value is refused with the reason.
"""

from __future__ import annotations

from collections import deque
import sys
import time

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from kamanbare_common import diagnostics as diag
from kamanbare_common.node import StartError, run_node
from kamanbare_common.params import declare
from kamanbare_common.qos import SENSOR_DATA
from kamanbare_common.qos import reliable as reliable_qos
from kamanbare_description.names import CHANNELS
from kamanbare_interfaces.msg import CpgState, SwitchStates

from . import params, theory
from .climbing import SEARCH_PATTERN, ClawParams, FootPathParams
from .controller import ControllerParams, GeneralController
from .input_guard import guard_node, oversized
from .legs import LegMappingParams
from .locomotion import LocomotionParams
from .matsuoka import METHODS
from .network import GAITS, LEGS, PRESETS, CpgConfig
from .param_safety import SURFACE_KEYS, check_feed, unsafe_change
from .sensor_frame import TOPIC as FRAME_TOPIC
from .sensor_frame import FrameMsg, channel_order, doubles, frame_accel, read_frame

DEFAULT = PRESETS['paper-tuned']
TICK_TOLERANCE_NS = 100_000   # a tick is due this close to its period (sim stamps are whole microseconds)
MAX_CMD_SPEED = 2.0           # m/s: cmd_vel beyond this is no command for this robot (nominal_speed's top)
MAX_CMD_YAW = 10.0            # rad/s
MAX_JOINT_ANGLE = 2 * np.pi   # rad: no potentiometer of a revolute joint reads beyond one turn
MAX_JOINT_SPEED = 1e4         # rad/s: beyond any finite difference of two readings one control tick apart
CHANNEL_INDEX = {c: i for i, c in enumerate(CHANNELS)}

# name: (default, description, (min, max) or None)
FLOAT_PARAMS = {
    'tr': (DEFAULT.tr, 'rise time constant Tr [s]', (1e-3, 10.0)),
    'ta': (DEFAULT.ta, 'adaptation time constant Ta [s]', (1e-3, 10.0)),
    'b': (DEFAULT.b, 'adaptation constant b', (0.0, 20.0)),
    'u0': (DEFAULT.u0, 'tonic drive u0 (sets the amplitude)', (0.0, 10.0)),
    'w_intra': (-DEFAULT.a, 'weight between flexor and extensor of one oscillator (-a), <= 0', (-10.0, 0.0)),
    'w_inter': (-DEFAULT.c, 'weight between same-type neurons of different oscillators (-c), <= 0',
                (-10.0, 0.0)),
    'integration_step': (0.001, 'largest CPG integration step [s]; each control tick is split into '
                         'steps no longer than this', (1e-4, 0.02)),
    'hip_gain': (1.0, 'hip reference J*1 = hip_gain * H [rad per unit H]', (-5.0, 5.0)),
    'duty_factor': (0.85, 'paper mapping: fraction of a cycle each foot is commanded on the surface',
                    (0.5, 0.95)),
    'foot_duty_factor': (0.85, 'foot mapping: fraction of a cycle in stance', (0.5, 0.95)),
    'j2_stance': (0.0, 'joint 2 reference in stance [rad]', (-1.5, 1.5)),
    'j2_lift': (0.35, 'joint 2 lift added at mid-swing [rad]', (-1.5, 1.5)),
    'j3_stance': (0.0, 'joint 3 reference in stance [rad]', (-1.5, 1.5)),
    'j3_lift': (0.25, 'joint 3 flexion added at mid-swing [rad]', (-1.5, 1.5)),
    'claw_open': (0.8, 'claw opening during swing [rad] (0 = closed)', (0.0, 1.6)),
    'nominal_speed': (0.05, 'body speed at the configured CPG period and hip_gain [m/s] (cmd_vel scaling)',
                      (0.001, 2.0)),
    'track': (0.30, 'lateral distance between left and right feet [m] (cmd_vel turning)', (0.01, 2.0)),
    'max_speed_ratio': (4.0, 'largest cmd_vel speed / nominal_speed', (1.0, 10.0)),
    'cmd_vel_timeout': (2.0, 'stand still, every claw closed, when cmd_vel stops for this long [s] (a supervisor '
                        'that died stops the robot); 0 = hold the last command', (0.0, 60.0)),
    'stand_transition': (0.5, 'time to blend into the standing posture [s]', (0.0, 5.0)),
    'stretch_gain': (0.5, 'closed loop: feed_i per rad of hip tracking error (stretch reflex)', (0.0, 10.0)),
    'stride': (0.08, 'foot mapping: stance stride the gait period is chosen for [m]', (0.01, 0.15)),
    'max_stride': (0.10, 'foot mapping: longest stance stride (leg reach) [m]', (0.01, 0.15)),
    'min_period': (1.0, 'foot mapping: shortest gait period [s] (claws need time to close and confirm)', (0.3, 10.0)),
    'max_period': (6.0, 'foot mapping: longest gait period [s]', (0.5, 30.0)),
    'surface_radius': (0.0, 'foot mapping: 0 = flat surface (wall, slope); > 0 the trunk radius [m] '
                       '(angular.z then moves the robot around the trunk)', (0.0, 5.0)),
    'foot_lift': (0.035, 'foot mapping: swing lift [m]', (0.0, 0.1)),
    'press': (-0.005, 'foot mapping: a swing aims this far into the surface [m] (negative: short of it; the '
              'landed foot then reaches on until the surface stops it)', (-0.03, 0.03)),
    'hug': (0.08, 'foot mapping: body origin this far above the surface at its centre line [m] (0: as started)',
            (0.0, 0.2)),
    'strain_relief': (0.5, 'foot mapping: time constant with which gripped feet give way to strain [s] (0: off)',
                      (0.0, 10.0)),
    'reach_speed': (0.03, 'bark: a landed foot goes on into the surface this fast until it is stopped [m/s]',
                    (0.001, 0.2)),
    'reach_depth': (0.012, 'bark: the furthest a landed foot goes on before its claw closes [m] (a trunk needs '
                    'more: its surface curves away from the feet)', (0.0, 0.08)),
    'standoff_rate': (0.01, 'foot mapping: rate at which supporting feet restore the body standoff [m/s]',
                      (0.0, 0.1)),
    'search_step': (0.03, 'support search: offset per try along the surface [m] (about one bark patch)',
                    (0.005, 0.06)),
    'search_depth': (0.008, 'support search: reach deeper into the surface [m]', (0.0, 0.03)),
    'settle_time': (0.06, 'bark: time a claw must look gripped before the grip counts [s]', (0.01, 1.0)),
    'slip_angle': (0.06, 'bark: a gripping claw closing this far past its grip angle has let go [rad]',
                   (0.01, 0.5)),
    'stall_time': (3.0, 'bark: a hold longer than this while commanded to move is reported [s]', (0.5, 60.0)),
    'probe_speed': (0.01, 'bark: a reaching foot near the fitted surface goes on this slowly [m/s]', (0.001, 0.1)),
    'probe_height': (0.004, 'bark: within this of the fitted surface a reaching foot probes slowly [m]',
                     (0.0, 0.03)),
    'probe_depth': (0.0012, 'bark: a probing foot this far short of its reference is on the surface [m]',
                    (0.0003, 0.01)),
    'arrive_tolerance': (0.0015, 'bark: a reaching foot this close to the fitted surface is on it [m] '
                         '(negative: never judged from the fit)', (-1.0, 0.01)),
    'touch_press': (0.001, 'bark: a landed foot, claw closing, is held this far into the surface [m]',
                    (-0.005, 0.005)),
    'claw_close_rate': (0.0, 'bark: fastest closing of a claw reference [rad/s] (0: at once)', (0.0, 50.0)),
    'fit_filter': (0.2, "bark, surface_from 'filtered': time constant of the gripped feet's measured offset from "
                   'their references [s]', (0.005, 10.0)),
    'attitude_rate': (0.1, 'foot mapping: rate at which supporting feet turn the body back parallel to the '
                      'surface [rad/s]', (0.0, 1.0)),
    'joint_margin': (0.1, 'foot mapping: foot targets keep every joint this far inside its range [rad]',
                     (0.0, 0.4)),
    'max_foot_tilt': (0.55, 'foot mapping, trunk: feet step out no further than where the bark slopes this much '
                      'against the body [rad]', (0.0, 1.2)),
}
INT_PARAMS = {
    'min_grips': (3, 'other claws that must grip before a claw opens (on bark it must be 3)', (0, 3)),
    'max_tries': (6, 'bark: support search tries before the robot stops and reports', (1, len(SEARCH_PATTERN))),
}
# the other parameters, in declaration order: name: (default, description, declare() keyword arguments)
OTHER_PARAMS = {
    'leg_mapping': ('paper', "'paper': hip = hip_gain * H (ground); 'foot': foot path + inverse kinematics (bark)",
                    dict(dynamic=True, choices=('paper', 'foot'))),
    'surface': ('ground', "'ground': claws follow the phase; 'bark': claws grip, coordinated from their sensors",
                dict(dynamic=True, choices=('ground', 'bark'))),
    'surface_from': ('filtered', "bark: where the gripped feet are for the surface fit: 'filtered' (references plus "
                     "the measured offset, low-passed), 'measured' (joint sensors) or 'references'",
                     dict(dynamic=True, choices=('filtered', 'measured', 'references'))),
    'upper_hold': (True, 'bark: the body moves only while both front (upper) claws grip (one upper claw alone '
                   'carries the weight\'s moment)', dict(dynamic=True)),
    'speed_compensation': (True, 'foot mapping: raise the stance speed by the measured hold fraction so that the '
                           'measured speed follows cmd_vel', dict(dynamic=True)),
    'feedback': (True, 'closed-loop CPG: claw sensors gate the rhythm, stretch reflex on feed_i', dict(dynamic=True)),
    'feed': ([0.0] * 8, 'constant feed_i input per neuron (8 values in [-10, 10], the scale of u0; open-loop CPG: '
             'zeros)', dict(dynamic=True)),
    'gait': ('walk', 'phase pattern: ' + ', '.join(f'{g} {GAITS[g]}' for g in GAITS),
             dict(dynamic=True, choices=tuple(GAITS))),
    'control_rate': (200.0, 'CPG update and publish rate [Hz] (ROS time)', dict(lo=1.0, hi=2000.0)),
    'integration_method': ('rk4', 'rk4 (default) or euler', dict(choices=tuple(METHODS))),
    'stand_until_cmd_vel': (False, 'stand (claws closed) until the first cmd_vel; false: walk at the nominal speed',
                            {}),
    'autostart': (True, 'start the CPG when the node starts', {}),
    'max_catchup': (0.1, 'longest ROS-time gap integrated in one tick [s]; a longer gap (a paused clock) is skipped '
                    'and reported', dict(lo=0.005, hi=10.0, dynamic=True)),
    'diagnostics_period': (0.25, 'period of the /diagnostics status [s of ROS time]; Mission Control hears '
                           'general_control by it', dict(lo=0.05, hi=60.0)),
    'output_rate': (0.0, 'cpg/output rate [Hz of ROS time]; 0 = every control tick', dict(lo=0.0, hi=2000.0)),
    'start_on_ground': (False, "surface bark: the robot starts on the ground in front of the surface; the gait "
                        "waits for the 'mount' service", {}),
    'lockstep': (False, 'tick on the sim\'s sensor frames (hardware/frame) instead of a timer', {}),
    'lockstep_timeout': (0.5, 'lockstep: longest wait for the previous tick\'s joint_states [wall s], then the tick '
                         'goes on with the last one and the wait is reported', dict(lo=0.001, hi=3600.0)),
}
MAPPING_KEYS = ('hip_gain', 'duty_factor', 'j2_stance', 'j2_lift', 'j3_stance', 'j3_lift', 'claw_open')


class GeneralControl(Node):
    def __init__(self, **kwargs):
        super().__init__('general_control', **kwargs)
        self.guard = guard_node(self)     # inputs rejected are counted; a callback error never ends the node
        D = self._declare
        for name, (default, desc, (lo, hi)) in FLOAT_PARAMS.items():
            D(name, float(default), desc, lo, hi, dynamic=True)
        for name, (default, desc, (lo, hi)) in INT_PARAMS.items():
            D(name, default, desc, lo, hi, step=1, dynamic=True)
        for name, (default, desc, options) in OTHER_PARAMS.items():
            D(name, default, desc, **options)

        method = self.get_parameter('integration_method').value
        gait = self.get_parameter('gait').value
        config = self._config_from({})
        config.validate()
        unsafe = self._unsafe({})
        if unsafe:
            raise StartError(unsafe)
        self.ctl = GeneralController(
            config, gait, self._mapping_from({}), self._loco_from({}), self._controller_params({}), method=method,
            stand=bool(self.get_parameter('stand_until_cmd_vel').value),
            running=bool(self.get_parameter('autostart').value), feed=self._feed_from({}),
            foot=self._foot_from({}), claws=self._claws_from({}))
        self._switches = np.zeros(16)
        self._reported = ''
        self._log_events()
        rate = self.get_parameter('control_rate').value
        self.lockstep = bool(self.get_parameter('lockstep').value)
        self.lock_timeout = float(self.get_parameter('lockstep_timeout').value)
        self.period_ns = int(round(1e9 / rate))
        out_rate = float(self.get_parameter('output_rate').value)
        self.output_period_ns = int(round(1e9 / out_rate)) if out_rate > 0 else 0
        self.next_output_ns = None
        self.next_tick_ns = None          # lockstep: stamp from which the next frame is a control tick
        self.pending = deque()            # lockstep: frames waiting for the previous tick's joint_states
        self.pending_since = 0.0
        self.last_frame_ns = None         # lockstep: the last frame taken
        self.last_refs = None             # lockstep: the references published for it
        self.js_ns = None                 # stamp of the last joint_states
        self.newest_frame_ns = None       # lockstep: the newest valid frame received (taken or waiting)
        self._vel = np.zeros(16)          # velocity estimate of the last joint_states (CHANNELS order)
        self.frames = self.lock_waits = self.lock_timeouts = 0
        self._lock_reported = 0
        self._frame_time = None

        # depth 100 on the per-tick topics: a slow reader (a recorder) must not be overrun
        self.pub_output = self.create_publisher(CpgState, 'cpg/output', 100)
        self.pub_refs = self.create_publisher(JointState, 'joint_references', 100)
        self._refs_msg, self._refs_names = JointState(), ()     # reused at every tick
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(Twist, 'cmd_vel', self._on_cmd_vel, 10)
        # keep all: in lockstep each of these messages is the one a tick waits for; with a bounded
        # history a flood from another publisher on the topic (a stray node, a bag played into the
        # graph) would push it out and stall the tick for the timeout
        reliable = reliable_qos(10, keep_all=True)
        if self.lockstep:
            self.create_subscription(JointState, 'joint_states', self._on_joint_states_lockstep, reliable)
            self.create_subscription(FrameMsg, FRAME_TOPIC, self._on_frame, reliable)
            self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(min(0.05, self.lock_timeout / 2), self._check_wait, clock=self.steady)
        else:
            self.create_subscription(JointState, 'joint_states', self._on_joint_states, SENSOR_DATA)
            self.create_subscription(SwitchStates, 'hardware/switches', self._on_switches, SENSOR_DATA)
            self.create_subscription(FrameMsg, FRAME_TOPIC, self._on_frame_switches, SENSOR_DATA)
        self.create_service(Trigger, 'cpg/start', self._on_start)
        self.create_service(Trigger, 'cpg/stop', self._on_stop)
        self.create_service(Trigger, 'cpg/reset', self._on_reset)
        self.create_service(SetBool, '~/mount', self._on_mount)          # <ns>/general_control/mount
        self.create_service(SetBool, '~/dismount', self._on_dismount)    # <ns>/general_control/dismount
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if not self.lockstep:
            self.create_timer(1.0 / rate, self._tick)
        self.create_timer(self.get_parameter('diagnostics_period').value, self._publish_diagnostics)
        clock = ('sensor frames (lockstep)' if self.lockstep
                 else 'sim time' if self.get_parameter('use_sim_time').value else 'system time')
        self.get_logger().info(
            f'CPG {config} gait {gait}, {method} at {rate:g} Hz on {clock}; '
            f'{"running" if self.ctl.running else "stopped (call cpg/start)"}')

    # -- parameters ---------------------------------------------------------------------------
    def _declare(self, name, default, description, lo=None, hi=None, step=0, dynamic=False, choices=None):
        return declare(self, name, default, description, lo, hi, step, dynamic, choices)

    def _value(self, changes, name):
        return changes[name] if name in changes else self.get_parameter(name).value

    def _config_from(self, changes) -> CpgConfig:
        v = lambda n: float(self._value(changes, n))  # noqa: E731
        return CpgConfig(tr=v('tr'), ta=v('ta'), b=v('b'), u0=v('u0'), a=-v('w_intra'), c=-v('w_inter'))

    def _mapping_from(self, changes) -> LegMappingParams:
        p = LegMappingParams(**{k: float(self._value(changes, k)) for k in MAPPING_KEYS})
        p.validate()
        return p

    def _loco_from(self, changes) -> LocomotionParams:
        v = lambda n: float(self._value(changes, n))  # noqa: E731
        return LocomotionParams(nominal_speed=v('nominal_speed'), track=v('track'), max_ratio=v('max_speed_ratio'))

    def _feed_from(self, changes) -> np.ndarray:
        why = check_feed(self._value(changes, 'feed'))
        if why:
            raise ValueError(why)
        return np.array(list(self._value(changes, 'feed')), dtype=float)

    def _unsafe(self, changes) -> str | None:
        """A change the robot's present state makes unsafe (param_safety), or None."""
        current = {k: self.get_parameter(k).value for k in (*SURFACE_KEYS, 'min_grips')}
        ctl = getattr(self, 'ctl', None)
        gripping = 0 if ctl is None else ctl.claws.n_gripping()
        return unsafe_change(changes, current, gripping)

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        try:
            config = self._config_from(changes)
            config.validate()
            mapping = self._mapping_from(changes)
            feed = self._feed_from(changes)
            gait = self._value(changes, 'gait')
            if gait not in GAITS:
                raise ValueError(f'gait must be one of {sorted(GAITS)}, got {gait!r}')
            self._controller_params(changes)
            self._foot_from(changes)
            self._claws_from(changes)
            step = float(self._value(changes, 'integration_step'))
            if step > 0.5 * min(config.tr, config.ta):
                raise ValueError(f'integration_step {step:g} s is too long for Tr {config.tr:g} s / Ta '
                                 f'{config.ta:g} s: keep it below half the smaller time constant')
            unsafe = self._unsafe(changes)
            if unsafe:
                raise ValueError(unsafe)
        except (ValueError, TypeError, OverflowError) as exc:
            self.get_logger().warn(f'refused parameter change {changes}: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        ok, why = theory.oscillation_condition(config.tr, config.ta, config.b, config.a)
        if not ok:
            self.get_logger().warn(f'accepted, but a lone oscillator cannot oscillate: {why}')
        if gait != self.ctl.cpg.gait:
            self.ctl.set_gait(gait)
        self.ctl.set_config(config)
        self.ctl.cpg.set_feed(feed)
        self.ctl.set_mapping(mapping)
        self.ctl.loco = self._loco_from(changes)
        self.ctl.p = self._controller_params(changes)
        self.ctl.set_foot(self._foot_from(changes))
        self.ctl.claws.p = self._claws_from(changes)
        return SetParametersResult(successful=True)

    def _controller_params(self, changes) -> ControllerParams:
        return params.controller_params(lambda n: (self.get_parameter(n).value if n == 'start_on_ground'
                                                   else self._value(changes, n)))

    def _foot_from(self, changes) -> FootPathParams:
        return params.foot_params(lambda n: self._value(changes, n))

    def _claws_from(self, changes) -> ClawParams:
        return params.claw_params(lambda n: self._value(changes, n))

    # -- sensors --------------------------------------------------------------------------------
    def _on_switches(self, msg: SwitchStates):
        idx = channel_order(msg.name)
        if idx is not None and len(msg.state) == len(CHANNELS):
            self._switches = np.asarray(msg.state, float)[idx]

    def _on_joint_states(self, msg: JointState):
        idx = channel_order(msg.name)
        if idx is None or len(msg.position) != len(CHANNELS):
            return
        pos = np.asarray(msg.position, float)[idx]
        if np.any(np.abs(pos) > MAX_JOINT_ANGLE):
            self.guard.reject('topic joint_states', f'a joint angle beyond ±{MAX_JOINT_ANGLE:.2f} rad')
            return
        vel = np.asarray(msg.velocity, float)[idx] if len(msg.velocity) == len(CHANNELS) else np.zeros(16)
        eff = np.asarray(msg.effort, float)[idx] if len(msg.effort) == len(CHANNELS) else None
        self._effort = eff
        if np.all(np.isfinite(pos)):
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            self.ctl.observe(t, pos, vel, self._switches, eff)

    def _on_frame_switches(self, msg: FrameMsg):
        t_ns, _, sw, _ = read_frame(msg)
        if t_ns is not None:
            self._switches = sw
            accel = frame_accel(msg) if self.ctl.wants_imu else None     # only a dismount uses it
            if accel is not None:
                self.ctl.observe_imu(t_ns * 1e-9, accel)

    # -- lockstep: one tick per sensor frame ----------------------------------------------------
    def _on_joint_states_lockstep(self, msg: JointState):
        idx = None if oversized(msg) else channel_order(msg.name)
        if idx is None or len(msg.velocity) != len(CHANNELS):
            self.guard.reject('topic joint_states', 'not the 16 channels with velocities')
            return
        t_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        # the boards answer the frames in order: joint_states older than the last ones, or of a tick the
        # sim cannot have reached yet, are no answer of theirs (a stray or replayed stream) and must not
        # move the tick bookkeeping back or ahead. The sim stops at the next control tick due after the
        # newest frame seen here (the boards answer the frames between at once, so their joint_states
        # may come before those frames do)
        if self.js_ns is not None and t_ns < self.js_ns:
            self.guard.reject('topic joint_states', f'stamp {t_ns * 1e-9:.3f} s is older than the last '
                              f'({self.js_ns * 1e-9:.3f} s)')
            return
        if self.newest_frame_ns is None or t_ns > self.newest_frame_ns + 2 * self.period_ns:
            self.guard.reject('topic joint_states', f'stamp {t_ns * 1e-9:.3f} s is past any tick the sim can '
                              'have reached')
            return
        vel = np.asarray(msg.velocity, float)[idx]
        if not np.all(np.abs(vel) <= MAX_JOINT_SPEED):     # also NaN
            self.guard.reject('topic joint_states', f'a velocity not finite or beyond {MAX_JOINT_SPEED:g} rad/s')
        else:
            self._vel = vel
            self.js_ns = t_ns
            self._try_frame()

    def _on_frame(self, msg: FrameMsg):
        t_ns, pos, sw, why = read_frame(msg)
        if why:
            self.guard.reject('topic hardware/frame', why)
            return
        if self.last_frame_ns is not None and t_ns <= self.last_frame_ns:
            if t_ns == self.last_frame_ns and self.last_refs is not None:
                self.pub_refs.publish(self.last_refs)     # the same frame offered again: the same answer
            return
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(sw))):
            self.guard.reject('topic hardware/frame', 'not finite')
            return
        if np.any(np.abs(pos) > MAX_JOINT_ANGLE) or np.any(np.abs(sw) > 1.0):
            self.guard.reject('topic hardware/frame', f'a potentiometer beyond ±{MAX_JOINT_ANGLE:.2f} rad or a '
                              'switch state outside [-1, 1]: no reading of this robot')
            return
        if any(f[0] >= t_ns for f in self.pending):
            return                              # the same frame offered again while it waits
        self.newest_frame_ns = t_ns
        if not self.pending:
            self.pending_since = time.monotonic()
        # frames are taken in order; below the sim's rate (control_rate lower) more than one can wait
        self.pending.append((t_ns, pos, sw, frame_accel(msg) if self.ctl.wants_imu else None))
        self._try_frame()

    def _try_frame(self):
        """Take waiting frames, oldest first, each once the joint_states of the frame before it
        (the boards' velocity estimate) are in."""
        while self.pending and (self.last_frame_ns is None
                                or (self.js_ns is not None and self.js_ns >= self.last_frame_ns)):
            self._take_frame(timed_out=False)

    def _check_wait(self):
        if self.pending and time.monotonic() - self.pending_since >= self.lock_timeout:
            self._take_frame(timed_out=True)
            self._try_frame()

    def _take_frame(self, timed_out: bool):
        t_ns, pos, sw, accel = self.pending.popleft()
        self.pending_since = time.monotonic()
        if timed_out:
            self.lock_timeouts += 1
            self.get_logger().warn(
                f'lockstep: no joint_states for the tick before t={t_ns * 1e-9:.3f} s within '
                f'{self.lock_timeout:g} s; going on with the last velocity estimate '
                f'({self.lock_timeouts} so far)', throttle_duration_sec=1.0)
        self.frames += 1
        t = t_ns * 1e-9
        self._switches = sw
        self.last_frame_ns = t_ns
        self._frame_time = t
        self.ctl.observe(t, pos, self._vel, sw, getattr(self, '_effort', None))
        if accel is not None:
            self.ctl.observe_imu(t, accel)      # the dismount's check of the body's pitch
        if self.next_tick_ns is None or t_ns >= self.next_tick_ns - TICK_TOLERANCE_NS:
            self.next_tick_ns = t_ns + self.period_ns
            self.last_refs = self._publish_tick(t_ns)
        if timed_out and self.lock_timeouts > self._lock_reported:
            self._publish_diagnostics()

    def _log_events(self):
        # one call site per severity: rclpy refuses a call site whose severity changes between calls
        log = self.get_logger()
        for ev in self.ctl.take_events():
            if ev.level == 'error':
                log.error(ev.text)
            elif ev.level == 'warn':
                log.warning(ev.text)
            else:
                log.info(ev.text)

    # -- trajectory reference ---------------------------------------------------------------------
    def _on_cmd_vel(self, msg: Twist):
        # lockstep: on the time of the last tick taken (the command applies from the next one)
        t = self._frame_time if self.lockstep and self._frame_time is not None else self._now_s()
        v, w = float(msg.linear.x), float(msg.angular.z)
        if not (abs(v) <= MAX_CMD_SPEED and abs(w) <= MAX_CMD_YAW):      # also NaN
            self.guard.reject('topic cmd_vel', f'linear.x {v:g} m/s, angular.z {w:g} rad/s: not finite or beyond '
                              f'{MAX_CMD_SPEED:g} m/s, {MAX_CMD_YAW:g} rad/s')
            return
        try:
            self.ctl.set_cmd_vel(v, w, t)
        except ValueError as exc:
            self.guard.reject('topic cmd_vel', str(exc))

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- services -----------------------------------------------------------------------------
    def _on_start(self, request, response):
        response.success = True
        response.message = 'already running' if self.ctl.running else 'started'
        self.ctl.running = True
        return response

    def _on_stop(self, request, response):
        response.success = True
        response.message = 'stopped: outputs held' if self.ctl.running else 'already stopped'
        self.ctl.running = False
        return response

    def _on_mount(self, request, response):
        if request.data:
            response.success, response.message = self.ctl.start_transition('mount')
        else:
            response.message = self.ctl.stop_transition()
            response.success = True
        self._log_events()
        return response

    def _on_dismount(self, request, response):
        if request.data:
            response.success, response.message = self.ctl.start_transition('dismount')
        else:
            response.message = self.ctl.stop_transition()
            response.success = True
        self._log_events()
        return response

    def _on_reset(self, request, response):
        self.ctl.reset()
        self.ctl.resets += 1
        self._log_events()
        response.success = True
        response.message = f'reset to the {self.ctl.cpg.gait} phase pattern'
        return response

    # -- control loop ---------------------------------------------------------------------------
    def _tick(self):
        self._publish_tick(self.get_clock().now().nanoseconds)

    def _publish_tick(self, t_ns: int):
        """Update the controller to t_ns and publish its references (and, when due, the CPG outputs)."""
        out = self.ctl.update(t_ns * 1e-9)
        self._log_events()
        if out is None:
            return None      # the foot mapping waits for its first joint sensor frame
        sec, nsec = divmod(t_ns, 1_000_000_000)
        refs = self._refs_msg
        names = tuple(out.names)
        if names != self._refs_names:      # set once (the channel names do not change)
            refs.name, self._refs_names = list(names), names
        refs.header.stamp = TimeMsg(sec=sec, nanosec=nsec)   # new objects: a reader may keep them
        refs.position = doubles(out.positions)
        self.pub_refs.publish(refs)      # the lockstep chain's critical path: first
        nxt = self.next_output_ns
        if nxt is not None and nxt - self.output_period_ns - TICK_TOLERANCE_NS <= t_ns < nxt - TICK_TOLERANCE_NS:
            return refs      # not yet due (a clock that jumped back publishes at once)
        self.next_output_ns = t_ns + self.output_period_ns
        cpg = self.ctl.cpg
        msg = CpgState(gait=cpg.gait, running=bool(self.ctl.running), leg=list(LEGS), output=doubles(out.h),
                       output_rate=doubles(out.hdot), u=doubles(cpg.u), v=doubles(cpg.v))
        msg.header.stamp = refs.header.stamp
        msg.header.frame_id = 'base_link'
        self.pub_output.publish(msg)
        return refs

    def _publish_diagnostics(self):
        name, ctl = self.get_name(), self.ctl
        if not ctl.running:
            level, message = diag.WARN, 'CPG stopped (outputs held)'
        elif ctl.cmd_timed_out:
            level, message = diag.WARN, 'cmd_vel timed out: standing still'
        elif ctl.stall:
            level, message = diag.WARN, f'gait stalled: {ctl.stall}'
        elif ctl.standing:
            level, message = diag.OK, 'standing, claws closed'
        else:
            level, message = diag.OK, f'CPG running, {ctl.cpg.gait}'
        values = dict(ctl.status())
        if self.lockstep:
            values.update(lockstep_frames=str(self.frames), lockstep_timeouts=str(self.lock_timeouts))
            if self.lock_timeouts > self._lock_reported:
                level = diag.WARN
                message = f"lockstep: {self.lock_timeouts} ticks went on without the previous tick's joint_states"
            self._lock_reported = self.lock_timeouts
        cpg = diag.status(f'{name}: cpg', level, message, values)
        report = ctl.claws.report
        if report:
            level, message = diag.ERROR, report
        elif any(ctl.claws.tries):
            # searching for a support point (a touchdown found nothing) is the recovery working, as is
            # the wait for a claw to grip at each touchdown: OK with what it does; only giving up
            # (max_tries failed) is an ERROR, which Mission Control acts on
            legs = ', '.join(f'LEG{k + 1} try {n}' for k, n in enumerate(ctl.claws.tries) if n)
            level, message = diag.OK, f'searching for a support point: {legs}'
        else:
            level, message = diag.OK, 'supported'
        support = diag.status(f'{name}: support', level, message, {
            'claw_states': ' '.join(s.name for s in ctl.claws.state),
            'gripping': ' '.join(str(int(g)) for g in ctl.claws.gripping),
            'no_support_events': ctl.claws.no_support_events, 'slips': ctl.claws.slips,
            'last_slip': ctl.claws.last_slip, 'hold_reason': ctl.claws.hold_reason,
            'tries': ' '.join(str(n) for n in ctl.claws.tries)})
        tr = ctl.transition
        if tr is not None and tr.state == 'failed':
            level, message = diag.ERROR, tr.status()
        else:
            level, message = diag.OK, tr.status() if tr is not None else (ctl.mount_report or f'mode {ctl.mode}')
        mount = diag.status(f'{name}: mount', level, message, {'mode': ctl.mode})
        self.pub_diag.publish(diag.array(self, [cpg, support, mount]))
        if report and report != self._reported:
            self._reported = report
            self.get_logger().error(report)


def main(args=None):
    return run_node(GeneralControl, args, 'general_control')


if __name__ == '__main__':
    sys.exit(main())
