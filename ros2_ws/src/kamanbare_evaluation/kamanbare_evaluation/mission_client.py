"""The mission driver's client over ROS: Mission Control's actions and services (kamanbare_interfaces).

:class:`RosMissionClient` sends the driver's goals with ``rclpy.action.ActionClient`` (feedback and
result callbacks fill in the driver's :class:`~kamanbare_evaluation.runner_mission.Call`) and its other
commands to ``mission/control`` (MissionCommand: stop, hold, reset) and ``mission/set_gait``
(SetGait). Nothing blocks: the runner's executor delivers the answers.
"""

from __future__ import annotations

import math

from .runner_mission import ABORTED, CANCELED, REJECTED, SUCCEEDED, Call

STATUS = {4: SUCCEEDED, 5: CANCELED, 6: ABORTED}        # action_msgs/GoalStatus STATUS_*


class RosMissionClient:
    def __init__(self, node):
        from rclpy.action import ActionClient

        from kamanbare_interfaces.action import ClimbTo, Descend, Dismount, Inspect, Mount
        from kamanbare_interfaces.srv import MissionCommand, SetGait
        self.node = node
        self.types = {'climb_to': ClimbTo, 'descend': Descend, 'inspect': Inspect, 'mount': Mount,
                      'dismount': Dismount}
        self.actions = {name: ActionClient(node, action, f'mission/{name}') for name, action in self.types.items()}
        self.MissionCommand, self.SetGait = MissionCommand, SetGait
        self.control = node.create_client(MissionCommand, 'mission/control')
        self.gait = node.create_client(SetGait, 'mission/set_gait')
        self._active: set = set()         # accepted goals without a result yet

    def available(self, command: str) -> bool:
        """Whether Mission Control's action (or service) for ``command`` is there now."""
        if command in self.actions:
            return self.actions[command].server_is_ready()
        return (self.gait if command == 'set_gait' else self.control).service_is_ready()

    def poll(self):
        """Goals accepted by a Mission Control that has gone since (killed, restarting) are lost."""
        for call in list(self._active):
            if call.done:
                self._active.discard(call)
            elif not self.actions[call.command].server_is_ready():
                call.lost = True
                self._active.discard(call)

    def ready(self) -> bool:
        """Mission Control's action servers and services are discovered."""
        return (all(a.server_is_ready() for a in self.actions.values()) and self.control.service_is_ready()
                and self.gait.service_is_ready())

    # ---- goals -------------------------------------------------------------------------------
    def send_goal(self, command: str, args: dict, now: float) -> Call:
        call = Call(command, dict(args), now)
        goal = self.types[command].Goal()
        if 'height' in args:
            goal.height = float(args['height'])
        future = self.actions[command].send_goal_async(goal, feedback_callback=lambda m: self._feedback(call, m))
        future.add_done_callback(lambda f: self._goal_response(call, f))
        return call

    @staticmethod
    def _feedback(call: Call, msg):
        fb = msg.feedback
        call.feedback = {'state': fb.state, 'height': fb.height, 'elapsed': fb.elapsed}

    def _goal_response(self, call: Call, future):
        try:
            handle = future.result()
        except Exception as e:  # noqa: BLE001 - the goal request failed: the step fails with why
            call.accepted, call.done, call.status, call.message = False, True, REJECTED, f'goal request failed: {e}'
            return
        call.handle = handle
        if not handle.accepted:
            call.accepted, call.done, call.status = False, True, REJECTED
            call.message = f'Mission Control rejected the {call.command} goal {call.args} (out of bounds)'
            return
        call.accepted = True
        self._active.add(call)
        handle.get_result_async().add_done_callback(lambda f: self._result(call, f))

    @staticmethod
    def _result(call: Call, future):
        try:
            res = future.result()
            r = res.result
            call.status = STATUS.get(res.status, ABORTED)
            call.message, call.state = r.message, r.state
            call.height = float(getattr(r, 'height', math.nan))
        except Exception as e:  # noqa: BLE001
            call.status, call.message = ABORTED, f'no result: {e}'
        call.done = True

    def cancel(self, call: Call):
        if call.handle is not None:
            call.handle.cancel_goal_async()

    # ---- services ----------------------------------------------------------------------------
    def call(self, command: str, args: dict, now: float) -> Call:
        call = Call(command, dict(args), now)
        if command == 'set_gait':
            req = self.SetGait.Request(gait=str(args.get('gait', '')), speed=float(args.get('speed') or 0.0))
            client = self.gait
        else:
            req = self.MissionCommand.Request(command=command)
            if args.get('height') is not None:
                req.set_height, req.height = True, float(args['height'])
            client = self.control
        if not client.service_is_ready():
            return call          # no answer: the driver sends it again after resend_after
        client.call_async(req).add_done_callback(lambda f: self._response(call, f))
        return call

    def _response(self, call: Call, future):
        try:
            r = future.result()
        except Exception as e:  # noqa: BLE001
            call.accepted, call.done, call.status, call.message = False, True, REJECTED, f'service call failed: {e}'
            return
        if call.command == 'set_gait':
            ok, call.state = bool(r.success), ''
            call.message = r.message
        else:
            ok, call.state, call.message = bool(r.accepted), r.state, r.message
        call.accepted, call.done, call.status = ok, True, SUCCEEDED if ok else REJECTED
