"""Mission Control's actions and typed services (kamanbare_interfaces), over :mod:`.goals`.

Actions (relative names, under the robot namespace):

* ``mission/climb_to`` (ClimbTo), ``mission/descend`` (Descend), ``mission/inspect`` (Inspect),
  ``mission/mount`` (Mount), ``mission/dismount`` (Dismount).

A goal whose arguments are outside the protocol's bounds (a height that is NaN, negative or above
``protocol.MAX_HEIGHT_M``) is rejected. Every other goal is accepted and its command goes to the
state machine exactly as a ``mission/command`` request would: a refusal then ends the goal at once
as aborted, with the refusal in ``result.message`` (``refused: <why>``), since an action's rejection
cannot carry a reason. Feedback (state, height, target, remaining distance, claws, elapsed time; the
mount/dismount stage) goes out at ``feedback_rate_hz``; the result says how it ended (goals.py). A
cancel request holds a climb or descent where it is and stops an inspection or a mount/dismount
sequence; a newer goal aborts the one before it.

Services: ``mission/control`` (MissionCommand: stop, hold, reset with an optional height) and
``mission/set_gait`` (SetGait, answered once General Control has switched, or with its refusal).
"""

from __future__ import annotations

import math

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future

from kamanbare_common.qos import reliable
from kamanbare_common.stamps import now_sec as seconds
from kamanbare_description.names import CLAWS
from kamanbare_interfaces.action import ClimbTo, Descend, Dismount, Inspect, Mount
from kamanbare_interfaces.msg import ClawState, InspectionSample
from kamanbare_interfaces.srv import MissionCommand, SetGait

from . import protocol
from .goals import CANCELED, SUCCEEDED, GoalTracker
from .state_machine import Outcome

SERVICE_QOS = reliable(1000)
ACTIONS = {'climb_to': ClimbTo, 'descend': Descend, 'inspect': Inspect, 'mount': Mount, 'dismount': Dismount}
CONTROL_COMMANDS = ('stop', 'hold', 'reset')


def goal_args(command: str, goal) -> dict:
    """The protocol arguments of an action goal; ValueError (the reason) when out of bounds."""
    raw = {'height': float(goal.height)} if command in ('climb_to', 'descend') else {}
    return protocol.validate_args(command, raw)


def sample_message(record: dict | None) -> InspectionSample:
    """An inspection record (environmental_inspection's JSON sample) as an InspectionSample."""
    m = InspectionSample()
    if not record:
        return m
    def num(key):
        v = record.get(key)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan
    stamp = num('stamp')
    if math.isfinite(stamp) and stamp >= 0:
        ns = int(round(stamp * 1e9))
        m.header.stamp.sec, m.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    m.header.frame_id = 'base_link'
    seq = record.get('seq')
    m.seq = seq if isinstance(seq, int) and 0 <= seq < 2 ** 32 else 0
    m.trigger = str(record.get('trigger') or '')
    m.height = num('height_m')
    m.height_valid = bool(record.get('height_valid'))
    m.height_method = str(record.get('height_method') or '')
    m.temperature, m.relative_humidity, m.illuminance = (num('temperature_c'), num('relative_humidity'),
                                                         num('illuminance_lux'))
    m.valid = bool(record.get('valid'))
    from diagnostic_msgs.msg import KeyValue
    faults = record.get('faults') if isinstance(record.get('faults'), dict) else {}
    m.faults = [KeyValue(key=str(k), value=str(v)) for k, v in faults.items()]
    m.mission_state = str(record.get('mission_state') or '')
    return m


class MissionActions:
    """The action servers and services of a MissionControl node (its state machine, _run, joints)."""

    def __init__(self, node, feedback_rate_hz: float):
        self.node = node
        self.tracker = GoalTracker(node.sm)
        self.handles: dict = {}            # goal serial -> (ServerGoalHandle, Future of its end)
        self.by_uuid: dict = {}            # goal uuid bytes -> Goal
        self.feedback_period = 1.0 / feedback_rate_hz
        self._last_feedback = -math.inf
        self._fed = 0                      # the goal whose first feedback (the acceptance) went out
        self.servers = [ActionServer(node, action, f'mission/{command}',
                                     execute_callback=self._executor_of(command),
                                     goal_callback=lambda g, c=command: self._on_goal(c, g),
                                     cancel_callback=self._on_cancel)
                        for command, action in ACTIONS.items()]
        # deep service queues: a base station may send hundreds of requests at once (the default
        # keep-last-10 would drop requests and responses of a burst)
        node.create_service(MissionCommand, 'mission/control', self._srv_control, qos_profile=SERVICE_QOS)
        # SetGait waits for General Control: a coroutine callback, which rclpy's EventsExecutor (the
        # composed mode's) cannot run; the service is made once the node spins and its executor is known
        self._gait_timer = node.create_timer(0.01, self._make_gait_service,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _make_gait_service(self):
        node = self.node
        if self._gait_timer is None:
            return
        node.destroy_timer(self._gait_timer)
        self._gait_timer = None
        events = type(node.executor).__name__ == 'EventsExecutor'
        if events:
            node.get_logger().info('mission/set_gait under the EventsExecutor: a gait change is answered when '
                                   "requested from general_control (its confirmation is not awaited)")
        # rclpy's own create_service: the input guard's wrapper is for plain functions
        Node.create_service(node, SetGait, 'mission/set_gait', self._srv_set_gait_now if events else
                            self._srv_set_gait, qos_profile=SERVICE_QOS)

    # ---- goals -------------------------------------------------------------------------------
    def _executor_of(self, command):
        async def execute(handle):          # a coroutine function: rclpy awaits it
            return await self._execute(command, handle)
        return execute

    def _on_goal(self, command, goal):
        try:
            goal_args(command, goal)
        except ValueError as e:
            self.node.get_logger().warning(f'{command} goal rejected: {e}')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_cancel(self, handle):
        goal = self.by_uuid.get(bytes(handle.goal_id.uuid))
        command = None if goal is None else self.tracker.cancel(goal)
        if command is None:
            return CancelResponse.REJECT
        self.node.get_logger().info(f'{goal.command} goal canceled: {command}')
        self.node._run(command, {})
        return CancelResponse.ACCEPT

    async def _execute(self, command, handle):
        node = self.node
        args = goal_args(command, handle.request)
        outcome = node._run(command, args)
        goal = self.tracker.begin(command, args, outcome, seconds(node))
        done = Future()
        self.handles[goal.serial] = (handle, done)
        self.by_uuid[bytes(handle.goal_id.uuid)] = goal
        self._finish_ended()
        if goal.active:
            self._feedback(goal, handle)
        if not done.done():
            await done
        self.by_uuid.pop(bytes(handle.goal_id.uuid), None)
        end = goal.end
        if end.status == SUCCEEDED:
            handle.succeed()
        elif end.status == CANCELED and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        result = ACTIONS[command].Result(success=end.success, message=end.message[:1000], state=end.state)
        if command in ('climb_to', 'descend'):
            result.height, result.elapsed = float(end.height), float(end.elapsed)
        elif command == 'inspect':
            result.sample = sample_message(node.requested_sample if end.success else None)
        else:
            result.on_surface = bool(node.sm.on_surface)
        return result

    def update(self):
        """After any change of the state machine: end the goals that ended."""
        self._finish_ended()

    def _finish_ended(self):
        for goal in self.tracker.update(seconds(self.node)):
            entry = self.handles.pop(goal.serial, None)
            if entry is not None and not entry[1].done():
                self.node.get_logger().info(f'{goal.command} goal {goal.end.status}: {goal.end.message}')
                entry[1].set_result(goal.end)

    def tick(self, now: float):
        """Periodic: feedback for the active goal."""
        self.update()
        goal = self.tracker.goal
        if goal is None or not goal.active or now - self._last_feedback < self.feedback_period - 1e-9:
            return
        entry = self.handles.get(goal.serial)
        if entry is not None:
            self._last_feedback = now
            self._feedback(goal, entry[0])

    def claws(self) -> list:
        joints, closed_max = self.node.joints, self.node.odometry.claw_support_max_rad
        out = []
        for name in CLAWS:
            angle = joints.get(name)
            out.append(ClawState(name=name, grip=ClawState.UNKNOWN,
                                 angle=math.nan if angle is None else float(angle),
                                 closed=angle is not None and angle <= closed_max))
        return out

    def _feedback(self, goal, handle):
        fb = self.tracker.feedback(goal, seconds(self.node))
        first = goal.serial != self._fed
        self._fed = goal.serial
        msg = ACTIONS[goal.command].Feedback(state=fb['state'], height=float(fb['height']), claws=self.claws(),
                                             elapsed=float(fb['elapsed']),
                                             message=(goal.outcome.message if first else self.node.sm.reason)[:500])
        if goal.command in ('climb_to', 'descend'):
            msg.target_height, msg.remaining = float(fb['target_height']), float(fb['remaining'])
        elif goal.command in ('mount', 'dismount'):
            msg.stage = str(getattr(self.node, 'transition_stage', '') or '')[:200]
        try:
            handle.publish_feedback(msg)
        except Exception as e:  # noqa: BLE001 - a goal handle destroyed under us (shutdown)
            self.node.get_logger().debug(f'feedback not sent: {e}')

    # ---- services ----------------------------------------------------------------------------
    def _srv_control(self, request, response):
        command = request.command
        if command not in CONTROL_COMMANDS:
            response.accepted, response.state = False, self.node.sm.state
            response.message = f'unknown command {command[:64]!r}: one of {list(CONTROL_COMMANDS)}'
            return response
        raw = {'height': float(request.height)} if command == 'reset' and request.set_height else {}
        try:
            args = protocol.validate_args(command, raw)
        except ValueError as e:
            response.accepted, response.state, response.message = False, self.node.sm.state, str(e)
            return response
        outcome = self.node._run(command, args)
        response.accepted, response.state, response.message = outcome.ok, outcome.state, outcome.message
        return response

    def _srv_set_gait_now(self, request, response):
        """SetGait without waiting for General Control (an executor without coroutine services)."""
        raw = {'gait': request.gait}
        if request.speed != 0.0:
            raw['speed'] = float(request.speed)
        try:
            args = protocol.validate_args('set_gait', raw)
            if args['gait'] == self.node.sm.gait:
                outcome = self.node._run('set_gait', args)
            else:
                answers = []
                self.node.set_gait(args, answers.append)
                outcome = answers[0] if answers else Outcome(True, self.node.sm.state,
                                                             f"gait {args['gait']} requested from general_control")
            ok, message = outcome.ok, outcome.message
        except Exception as e:  # noqa: BLE001 - a failure answers the request, never ends the node
            ok, message = False, str(e)[:300]
        response.success, response.message = ok, message
        response.gait, response.speed = self.node.sm.gait, float(self.node.sm.speed)
        return response

    async def _srv_set_gait(self, request, response):
        raw = {'gait': request.gait}
        if request.speed != 0.0:
            raw['speed'] = float(request.speed)
        try:
            args = protocol.validate_args('set_gait', raw)
        except ValueError as e:
            ok, message = False, str(e)
        else:
            answered = Future()
            try:
                if args['gait'] == self.node.sm.gait:      # the speed only: Mission Control's own setting
                    answered.set_result(self.node._run('set_gait', args))
                else:                                     # General Control's gait parameter, then the answer
                    self.node.set_gait(args, answered.set_result)
                if not answered.done():
                    await answered
                outcome = answered.result()
                ok, message = outcome.ok, outcome.message
            except Exception as e:  # noqa: BLE001 - a failure answers the request, never ends the node
                self.node.get_logger().error(f'mission/set_gait: {type(e).__name__}: {e}')
                ok, message = False, f'internal error: {type(e).__name__}: {e}'[:300]
        response.success, response.message = ok, message
        response.gait, response.speed = self.node.sm.gait, float(self.node.sm.speed)
        return response
