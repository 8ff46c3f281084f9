"""The Actuators Control node: the four motor boards of Kamanbare in one process.

One node hosts all four boards (16 channels). The real robot has one board per leg; here the sim
takes one 16-channel PWM frame per control tick (lockstep), so a single node answering each
potentiometer frame with one complete command keeps the loop deterministic. The ROS-free board
logic (``boards.py``) is the same per channel either way.

Subscribes ``hardware/potentiometers`` and ``hardware/switches`` (from the sim or the real boards),
``joint_references`` (from general_control) and the transient-local ``robot_description`` (joint
limits; or the ``urdf_path`` parameter). For every potentiometer frame it publishes
``motor_commands`` (JointState, effort = PWM duty, stamped with the frame's stamp) and
``joint_states`` (position = potentiometer angle, velocity = estimate, effort = commanded duty).
``/diagnostics``: one status per board (``actuators_control: LEG1 board`` ...). Service ``enable``
(std_srvs/SetBool).
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from kamanbare_general_control.node_main import spin_node
from kamanbare_general_control.robot_names import CHANNELS, LEGS

from .boards import INDEX, KINDS, BoardParams, Gains, MotorBoards, default_gains
from .urdf_limits import channel_limits

LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)


def _desc(text, lo, hi):
    return ParameterDescriptor(description=text, type=ParameterType.PARAMETER_DOUBLE,
                               floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)])


class ActuatorsControl(Node):
    def __init__(self):
        super().__init__('actuators_control')
        defaults = default_gains()
        for kind in KINDS:
            g = defaults[kind]
            self.declare_parameter(f'{kind}.kp', g.kp, _desc(f'{kind} proportional gain [duty/rad]', 0.0, 200.0))
            self.declare_parameter(f'{kind}.ki', g.ki, _desc(f'{kind} integral gain [duty/(rad s)]', 0.0, 500.0))
            self.declare_parameter(f'{kind}.kd', g.kd, _desc(f'{kind} derivative gain [duty s/rad]', 0.0, 20.0))
            self.declare_parameter(f'{kind}.i_limit', g.i_limit,
                                   _desc(f'{kind} largest integral contribution [duty]', 0.0, 1.0))
        bp = BoardParams()
        self.declare_parameter('watchdog_timeout', bp.watchdog_timeout,
                               _desc('hold posture when references stop for this long [s]', 0.01, 10.0))
        self.declare_parameter('vel_filter', bp.vel_filter, _desc('velocity estimate time constant [s]', 0.0, 1.0))
        self.declare_parameter('tracking_warn', bp.tracking_warn,
                               _desc('tracking error reported as WARN [rad]', 0.001, 3.0))
        self.declare_parameter('urdf_path', '', ParameterDescriptor(
            description='URDF with the joint limits; empty: use the robot_description topic',
            type=ParameterType.PARAMETER_STRING, read_only=True))
        self.boards = None
        self.switches = np.zeros(len(CHANNELS))
        self.last_t = None
        self.pending_refs = None
        self.frames = 0
        self.limits_problem = 'waiting for robot_description'

        self.pub_cmd = self.create_publisher(JointState, 'motor_commands', 10)
        self.pub_js = self.create_publisher(JointState, 'joint_states', 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, 'hardware/potentiometers', self._on_pots, 10)
        self.create_subscription(JointState, 'hardware/switches', self._on_switches, 10)
        self.create_subscription(JointState, 'joint_references', self._on_refs, 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(String, 'robot_description', self._on_description, latched)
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
    def _on_switches(self, msg: JointState):
        for name, value in zip(msg.name, msg.position):
            i = INDEX.get(name)
            if i is not None:
                self.switches[i] = value

    def _on_refs(self, msg: JointState):
        if self.boards is None:
            return
        t = self.last_t if self.last_t is not None else msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        problems = self.boards.set_references(msg.name, msg.position, t)
        if problems:
            self.get_logger().warn('joint_references: ' + '; '.join(problems[:3]),
                                   throttle_duration_sec=1.0)

    def _on_pots(self, msg: JointState):
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        pos = np.full(len(CHANNELS), np.nan)
        for name, value in zip(msg.name, msg.position):
            i = INDEX.get(name)
            if i is not None:
                pos[i] = value
        duty = np.zeros(len(CHANNELS))
        vel = np.zeros(len(CHANNELS))
        if self.boards is not None and np.all(np.isfinite(pos)):
            try:
                duty = self.boards.update(t, pos, self.switches)
            except ValueError as exc:
                self.get_logger().error(f'potentiometer frame rejected: {exc}', throttle_duration_sec=1.0)
            vel = self.boards.vel
        elif self.boards is not None:
            self.get_logger().error('potentiometer frame incomplete or not finite: zero PWM',
                                    throttle_duration_sec=1.0)
        self.last_t = t
        self.frames += 1
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.name = list(CHANNELS)
        cmd.effort = [float(x) for x in duty]
        self.pub_cmd.publish(cmd)
        js = JointState()
        js.header.stamp = msg.header.stamp
        js.name = list(CHANNELS)
        js.position = [float(x) if np.isfinite(x) else 0.0 for x in pos]
        js.velocity = [float(x) for x in vel]
        js.effort = [float(x) for x in duty]
        self.pub_js.publish(js)

    def _publish_diagnostics(self):
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        if self.boards is None:
            arr.status = [DiagnosticStatus(level=DiagnosticStatus.ERROR, name=f'{self.get_name()}: {leg} board',
                                           hardware_id=f'motor_board_{k + 1}', message=self.limits_problem)
                          for k, leg in enumerate(LEGS)]
        else:
            for k, (level, message, values) in enumerate(self.boards.board_status()):
                arr.status.append(DiagnosticStatus(
                    level=LEVELS[level], name=f'{self.get_name()}: {LEGS[k]} board',
                    hardware_id=f'motor_board_{k + 1}', message=message,
                    values=[KeyValue(key=a, value=b) for a, b in values.items()]))
        self.pub_diag.publish(arr)


def main(args=None):
    return spin_node(ActuatorsControl, args, 'actuators_control')


if __name__ == '__main__':
    sys.exit(main())
