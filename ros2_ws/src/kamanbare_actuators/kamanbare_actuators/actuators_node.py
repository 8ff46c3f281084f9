"""The Actuators Control node: the four motor boards of Kamanbare in one process.

One node hosts all four boards (16 channels). The real robot has one board per leg; here the sim
takes one 16-channel PWM frame per control tick (lockstep), so a single node answering each
potentiometer frame with one complete command keeps the loop deterministic. The ROS-free board
logic (``boards.py``) is the same per channel either way.

Subscribes the sensor frame ``hardware/frame`` (``kamanbare_general_control.sensor_frame``:
potentiometers and end switches; from the sim), or, until such a frame arrives,
``hardware/potentiometers`` and ``hardware/switches`` (separate sensor topics, e.g. of real boards
or a replay); ``joint_references`` (from general_control) and the transient-local
``robot_description`` (joint limits; or the ``urdf_path`` parameter). For every sensor frame it
publishes ``motor_commands`` (JointState, effort = PWM duty) and then ``joint_states`` (position =
potentiometer angle, velocity = estimate, effort = commanded duty), both stamped with the frame's
stamp: the command first, since the sim steps on it. ``/diagnostics``: one status per board
(``actuators_control: LEG1 board`` ...) and ``actuators_control: lockstep``. Service ``enable``
(std_srvs/SetBool).

``lockstep: true``: a frame is answered only once the joint_references for its tick have arrived
(references are due every 1/``reference_rate`` s of frame time); before the first reference no
frame is answered (the sim holds its start), later a frame waits at most ``lockstep_timeout``
wall seconds, then is answered with the references there are (the boards' watchdog applies) and
the wait is reported. A frame offered again with the same stamp gets the same answer.

Inputs are checked at the edge (``kamanbare_general_control.input_guard``; counted, reported as
``actuators_control: inputs``): oversized messages, potentiometer readings that are not finite or
beyond the joint limits (boards.py), and, in lockstep, joint_references whose stamp is not the tick
being answered or the next one (from the last frame answered to two reference periods past the
newest frame): only a publisher that follows the sim's frames drives the joints, so a stray or
replayed stream of references (e.g. a bag played into the live graph while Mission Control is
idle) is dropped and counted instead of moving the robot. Limits: a publisher that copies the
frames' stamps is indistinguishable from general_control (the DDS domain is trusted,
kamanbare_mission PROTOCOL.md); more than one publisher on joint_references is reported. Without
lockstep references are taken from any publisher.
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from kamanbare_common import diagnostics as diag
from kamanbare_common.node import run_node
from kamanbare_common.params import declare
from kamanbare_common.qos import LATCHED
from kamanbare_common.qos import reliable as reliable_qos
from kamanbare_description.names import CHANNELS, LEGS
from kamanbare_general_control.input_guard import guard_node, oversized
from kamanbare_general_control.sensor_frame import TOPIC as FRAME_TOPIC
from kamanbare_general_control.sensor_frame import FrameMsg, doubles, read_frame
from kamanbare_interfaces.msg import SwitchStates

from .boards import INDEX, KINDS, BoardParams, Gains, MotorBoards, default_gains
from .urdf_limits import channel_limits

TICK_TOLERANCE_NS = 100_000   # as general_control: a reference is due this close to its period


class ActuatorsControl(Node):
    def __init__(self):
        super().__init__('actuators_control')
        self.guard = guard_node(self)     # inputs rejected are counted; a callback error never ends the node
        self.newest_ns = None             # lockstep: the newest frame stamp seen
        defaults = default_gains()
        for kind in KINDS:
            g = defaults[kind]
            declare(self, f'{kind}.kp', g.kp, f'{kind} proportional gain [duty/rad]', 0.0, 200.0, dynamic=True)
            declare(self, f'{kind}.ki', g.ki, f'{kind} integral gain [duty/(rad s)]', 0.0, 500.0, dynamic=True)
            declare(self, f'{kind}.kd', g.kd, f'{kind} derivative gain [duty s/rad]', 0.0, 20.0, dynamic=True)
            declare(self, f'{kind}.i_limit', g.i_limit, f'{kind} largest integral contribution [duty]', 0.0, 1.0,
                    dynamic=True)
        bp = BoardParams()
        declare(self, 'watchdog_timeout', bp.watchdog_timeout, 'hold posture when references stop for this long [s]',
                0.01, 10.0, dynamic=True)
        declare(self, 'vel_filter', bp.vel_filter, 'velocity estimate time constant [s]', 0.0, 1.0, dynamic=True)
        declare(self, 'tracking_warn', bp.tracking_warn, 'tracking error reported as WARN [rad]', 0.001, 3.0,
                dynamic=True)
        declare(self, 'lockstep', False, 'answer a sensor frame only with the joint_references of its tick')
        declare(self, 'lockstep_timeout', 0.5,
                "lockstep: longest wait for a tick's joint_references [wall s] once they have started", 0.001, 3600.0)
        declare(self, 'reference_rate', 200.0,
                "lockstep: general_control's control_rate (a reference is due every 1/rate s)", 1.0, 2000.0)
        declare(self, 'urdf_path', '', 'URDF with the joint limits; empty: use the robot_description topic')
        self.boards = None
        self.switches = np.zeros(len(CHANNELS))
        self.last_t = None
        self.pending_refs = None
        self.frames = 0
        self.limits_problem = 'waiting for robot_description'
        self.lockstep = bool(self.get_parameter('lockstep').value)
        self.lock_timeout = float(self.get_parameter('lockstep_timeout').value)
        self.ref_period_ns = int(round(1e9 / float(self.get_parameter('reference_rate').value)))
        self.frame_seen = False          # hardware/frame arrives: the separate sensor topics are not used
        self.pending = None              # lockstep: (stamp ns, positions, switches) waiting for references
        self.pending_since = 0.0
        self.refs_ns = None              # stamp of the last joint_references
        self.answered_ns = None          # lockstep: the last frame answered, and its answer
        self.answer = None
        self.lock_timeouts = 0
        self._lock_reported = 0

        # depth 100 on the per-tick topics: a slow reader (a recorder) must not be overrun
        self.pub_cmd = self.create_publisher(JointState, 'motor_commands', 100)
        self.pub_js = self.create_publisher(JointState, 'joint_states', 100)
        self._js_msg, self._cmd_msg = JointState(name=list(CHANNELS)), JointState(name=list(CHANNELS))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # keep all: in lockstep each of these messages is the one a tick waits for; with a bounded
        # history a flood from another publisher on the topic (a stray node, a bag played into the
        # graph) would push it out and stall the tick for the timeout
        reliable = reliable_qos(10, keep_all=True)
        self.create_subscription(FrameMsg, FRAME_TOPIC, self._on_frame, reliable)
        self.create_subscription(JointState, 'hardware/potentiometers', self._on_pots, 10)
        self.create_subscription(SwitchStates, 'hardware/switches', self._on_switches, 10)
        self.create_subscription(JointState, 'joint_references', self._on_refs, reliable)
        if self.lockstep:
            self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(min(0.05, self.lock_timeout / 2), self._check_wait, clock=self.steady)
        self.create_subscription(String, 'robot_description', self._on_description, LATCHED)
        self.create_service(SetBool, 'enable', self._on_enable)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0, self._publish_diagnostics)
        path = self.get_parameter('urdf_path').value
        if path:
            try:
                with open(path) as fh:
                    self._load_limits(fh.read(), path)
            except OSError as exc:
                self.limits_problem = f'cannot read urdf_path {path}: {exc}'
                self.get_logger().error(self.limits_problem)

    # -- configuration ---------------------------------------------------------------------------
    def _board_params(self, changes=None) -> BoardParams:
        changes = changes or {}
        v = lambda n: float(changes[n] if n in changes else self.get_parameter(n).value)  # noqa: E731
        gains = {k: Gains(v(f'{k}.kp'), v(f'{k}.ki'), v(f'{k}.kd'), v(f'{k}.i_limit')) for k in KINDS}
        return BoardParams(gains=gains, vel_filter=v('vel_filter'), watchdog_timeout=v('watchdog_timeout'),
                           tracking_warn=v('tracking_warn'))

    def _load_limits(self, urdf: str, source: str):
        try:
            lower, upper = channel_limits(urdf)
        except ValueError as exc:
            self.limits_problem = f'{source}: {exc}'
            self.get_logger().error(self.limits_problem)
            return
        if self.boards is None:
            self.boards = MotorBoards(lower, upper, self._board_params())
            self.limits_problem = ''
            self.get_logger().info(f'joint limits from {source}; 4 boards, 16 channels ready')

    def _on_description(self, msg: String):
        if self.boards is None and not self.get_parameter('urdf_path').value:
            self._load_limits(msg.data, 'robot_description')

    def _on_set_parameters(self, params):
        changes = {p.name: p.value for p in params}
        try:
            bp = self._board_params(changes)
            for kind in KINDS:
                bp.gains[kind].validate(kind)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if self.boards is not None:
            for kind in KINDS:
                self.boards.set_gains(kind, bp.gains[kind])
            self.boards.p.vel_filter = bp.vel_filter
            self.boards.p.watchdog_timeout = bp.watchdog_timeout
            self.boards.p.tracking_warn = bp.tracking_warn
        return SetParametersResult(successful=True)

    def _on_enable(self, request, response):
        if self.boards is None:
            response.success = False
            response.message = f'boards not ready: {self.limits_problem}'
            return response
        self.boards.enabled = bool(request.data)
        response.success = True
        response.message = 'enabled' if request.data else 'disabled: zero PWM on the joints, claws hold'
        self.get_logger().info(response.message)
        return response

    # -- data ------------------------------------------------------------------------------------
    @staticmethod
    def _ordered(names, values):
        out = np.full(len(CHANNELS), np.nan)
        for name, value in zip(names, values):
            i = INDEX.get(name)
            if i is not None:
                out[i] = value
        return out

    def _on_switches(self, msg: SwitchStates):
        if self.frame_seen or oversized(msg) or len(msg.state) != len(msg.name):
            return
        for name, value in zip(msg.name, msg.state):
            i = INDEX.get(name)
            if i is not None:
                self.switches[i] = value

    def _refs_in_step(self, stamp: int) -> bool:
        """Lockstep: a reference for the tick being answered or the next one (module docstring)."""
        if self.newest_ns is None:
            return False
        low = self.answered_ns if self.answered_ns is not None else self.newest_ns
        return low <= stamp <= self.newest_ns + 2 * self.ref_period_ns

    def _on_refs(self, msg: JointState):
        if self.boards is None:
            return
        why = oversized(msg)
        if why:
            self.guard.reject('topic joint_references', why)
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self.lockstep and not self._refs_in_step(stamp):
            self.guard.reject('topic joint_references', f'stamp {stamp * 1e-9:.3f} s is not the tick being answered '
                              f'(frames up to {(self.newest_ns or 0) * 1e-9:.3f} s)')
            return
        if self.lockstep:
            t = stamp * 1e-9          # the tick the references are for (the next frame answered)
        else:
            t = self.last_t if self.last_t is not None else stamp * 1e-9
        problems = self.boards.set_references(msg.name, msg.position, t)
        if problems:
            self.guard.reject('topic joint_references', '; '.join(problems[:3]))
        if self.refs_ns is None or stamp > self.refs_ns:
            self.refs_ns = stamp
        self._try_answer()

    def _on_pots(self, msg: JointState):
        if self.frame_seen:
            return
        why = oversized(msg)
        if why:
            self.guard.reject('topic hardware/potentiometers', why)
            return
        self._frame(msg.header.stamp, self._ordered(msg.name, msg.position), None)

    def _on_frame(self, msg: FrameMsg):
        t_ns, pos, sw, why = read_frame(msg)
        if why:
            self.guard.reject('topic hardware/frame', why)
            return
        self.frame_seen = True
        self._frame(msg.header.stamp, pos, np.where(np.isfinite(sw), sw, 0.0))

    def _frame(self, stamp, pos, switches):
        if not self.lockstep:
            if switches is not None:
                self.switches = switches
            self._answer(stamp, pos)
            return
        t_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        if self.newest_ns is None or t_ns > self.newest_ns:
            self.newest_ns = t_ns
        if self.answered_ns is not None and t_ns <= self.answered_ns:
            if t_ns == self.answered_ns and self.answer is not None:
                for pub, m in zip((self.pub_js, self.pub_cmd), self.answer):
                    pub.publish(m)        # the same frame offered again: the same answer
            return
        if switches is not None:
            self.switches = switches      # (only a frame of a tick to answer: an old one changes nothing)
        if self.pending is not None:
            p_stamp = self.pending[0]
            if p_stamp.sec * 1_000_000_000 + p_stamp.nanosec == t_ns:
                self.pending = (stamp, pos, self.switches.copy())     # the same tick again: keep waiting
                return
            self._answer_pending(timed_out=True)   # a newer frame: the older one cannot wait longer
        self.pending = (stamp, pos, self.switches.copy())
        self.pending_since = time.monotonic()
        self._try_answer()

    def _refs_ready(self, t_ns: int) -> bool:
        return self.refs_ns is not None and (self.refs_ns >= t_ns
                                             or t_ns < self.refs_ns + self.ref_period_ns - TICK_TOLERANCE_NS)

    def _try_answer(self):
        if self.pending is None or self.boards is None:
            return
        stamp = self.pending[0]
        if self._refs_ready(stamp.sec * 1_000_000_000 + stamp.nanosec):
            self._answer_pending(timed_out=False)

    def _check_wait(self):
        # before the first reference (and the joint limits) there is no timeout: the sim holds its start
        if (self.pending is not None and self.boards is not None and self.refs_ns is not None
                and time.monotonic() - self.pending_since >= self.lock_timeout):
            self._answer_pending(timed_out=True)

    def _answer_pending(self, timed_out: bool):
        stamp, pos, switches = self.pending
        self.pending = None
        if timed_out:
            self.lock_timeouts += 1
            self.get_logger().warn(
                f'lockstep: no joint_references for t={stamp.sec + stamp.nanosec * 1e-9:.3f} s within '
                f'{self.lock_timeout:g} s; answered with the last ones ({self.lock_timeouts} so far)',
                throttle_duration_sec=1.0)
        self.switches = switches
        self.answered_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        self.answer = self._answer(stamp, pos)
        if timed_out:
            self._publish_diagnostics()

    def _answer(self, stamp, pos):
        t = stamp.sec + stamp.nanosec * 1e-9
        duty = np.zeros(len(CHANNELS))
        vel = np.zeros(len(CHANNELS))
        if self.boards is not None:
            before = self.boards.rejected_readings
            try:
                duty = self.boards.update(t, pos, self.switches)
            except ValueError as exc:
                self.guard.reject('topic hardware/frame', f'{exc}: zero PWM')
            if self.boards.rejected_readings > before:
                self.guard.reject('topic hardware/frame', self.boards.last_problem)
            vel = self.boards.vel
        self.last_t = t
        self.frames += 1
        js, cmd = self._js_msg, self._cmd_msg      # reused (only the answer of the last frame is kept)
        if self.boards is not None and self.boards.pos is not None and self.boards.t == t:
            pos = self.boards.pos          # the readings the boards accepted (a rejected one: the last good)
        effort = doubles(np.asarray(duty, dtype=np.float64))
        cmd.header.stamp = stamp
        cmd.effort = effort
        # the command first: the sim steps on it (the lockstep chain's critical path); general_control
        # needs these joint_states only with the next frame, after the sim's step
        self.pub_cmd.publish(cmd)
        js.header.stamp = stamp
        js.position = doubles(np.where(np.isfinite(pos), pos, 0.0))
        js.velocity = doubles(np.asarray(vel, dtype=np.float64))
        js.effort = effort
        self.pub_js.publish(js)
        return js, cmd

    def _publish_diagnostics(self):
        writers = self.count_publishers('joint_references')
        if writers > 1:          # a source check: general_control is the one publisher of the references
            self.guard.reject('topic joint_references', f'{writers} publishers (expected 1, general_control)')
        name = self.get_name()
        if self.boards is None:
            statuses = [diag.status(f'{name}: {leg} board', diag.ERROR, self.limits_problem,
                                    hardware_id=f'motor_board_{k + 1}') for k, leg in enumerate(LEGS)]
        else:
            statuses = [diag.status(f'{name}: {LEGS[k]} board', level, message, values,
                                    hardware_id=f'motor_board_{k + 1}')
                        for k, (level, message, values) in enumerate(self.boards.board_status())]
        if self.lockstep:
            late = self.lock_timeouts > self._lock_reported
            self._lock_reported = self.lock_timeouts
            waiting = self.refs_ns is None
            statuses.append(diag.status(
                f'{name}: lockstep', diag.WARN if late else diag.OK,
                (f'{self.lock_timeouts} frames answered without their joint_references' if late
                 else 'waiting for the first joint_references' if waiting else 'running'),
                {'frames': self.frames, 'timeouts': self.lock_timeouts}))
        self.pub_diag.publish(diag.array(self, statuses))


def main(args=None):
    return run_node(ActuatorsControl, args, 'actuators_control')


if __name__ == '__main__':
    sys.exit(main())
