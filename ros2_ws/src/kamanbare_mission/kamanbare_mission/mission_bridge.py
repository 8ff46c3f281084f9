"""Communication's side of Mission Control: protocol requests as goals and service calls, their
answers as protocol replies. JSON exists only at the TCP boundary (server.py); this module takes
parsed requests and hands back reply objects.

* ``climb_to``, ``descend``, ``inspect``, ``mount``, ``dismount`` become goals of Mission Control's
  actions (kamanbare_interfaces). The reply is sent at the goal's first feedback (Mission Control
  accepted it: ``{"accepted": true, "state": ..., "message": ...}``) or at its result when that
  comes first; a result with ``refused: <why>`` is Mission Control's refusal and becomes a
  ``refused`` error with that reason, and a rejected goal a ``refused`` error too. Each goal's later
  feedback and its result are pushed on the ``goals`` stream (PROTOCOL.md).
* ``stop``, ``hold``, ``reset`` go to ``mission/control`` (MissionCommand), ``set_gait`` to
  ``mission/set_gait`` (SetGait); the response is the reply.

:func:`goal_reply`, :func:`result_push` and :func:`control_reply` are the pure translations (tested
without ROS); :class:`MissionBridge` is the rclpy glue, run in the executor's thread.
"""

from __future__ import annotations

import math

from kamanbare_common.qos import reliable

from . import protocol

GOAL_COMMANDS = ('climb_to', 'descend', 'inspect', 'mount', 'dismount')
REFUSED_PREFIX = 'refused: '
STATUS_NAMES = {4: 'succeeded', 5: 'canceled', 6: 'aborted'}      # action_msgs/GoalStatus


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def goal_reply(rid, command: str, feedback=None, result=None, status: int | None = None) -> dict:
    """The protocol reply to a goal request, from its first feedback or (if first) its result."""
    if result is not None:
        message = str(result.message)
        if message.startswith(REFUSED_PREFIX):
            return protocol.reply_object(rid, error=(protocol.REFUSED, message[len(REFUSED_PREFIX):]))
        return protocol.reply_object(rid, {'accepted': True, 'state': result.state, 'message': message,
                                           'goal': str(rid), 'status': STATUS_NAMES.get(status, 'aborted')})
    return protocol.reply_object(rid, {'accepted': True, 'state': feedback.state,
                                       'message': feedback.message or f'{command} goal accepted', 'goal': str(rid)})


def feedback_push(gid, command: str, fb) -> dict:
    out = {'goal': gid, 'command': command, 'event': 'feedback', 'state': fb.state, 'message': fb.message,
           'height_m': _num(fb.height),
           'elapsed_s': _num(fb.elapsed)}
    if hasattr(fb, 'remaining'):
        out.update(target_height_m=_num(fb.target_height), remaining_m=_num(fb.remaining))
    if getattr(fb, 'stage', ''):
        out['stage'] = fb.stage
    out['claws'] = {c.name: {'angle': _num(c.angle), 'closed': bool(c.closed)} for c in fb.claws}
    return out


def result_push(gid, command: str, status: int | None, result) -> dict:
    out = {'goal': gid, 'command': command, 'event': 'result', 'status': STATUS_NAMES.get(status, 'aborted'),
           'success': bool(result.success), 'message': result.message, 'state': result.state}
    if hasattr(result, 'height'):
        out['height_m'] = _num(result.height)
    if hasattr(result, 'on_surface'):
        out['on_surface'] = bool(result.on_surface)
    return out


def sample_dict(m) -> dict:
    """An InspectionSample as the protocol's inspection record (PROTOCOL.md, the inspection stream)."""
    return {'seq': int(m.seq), 'stamp': m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, 'trigger': m.trigger,
            'height_m': _num(m.height), 'height_method': m.height_method, 'height_valid': bool(m.height_valid),
            'temperature_c': _num(m.temperature), 'relative_humidity': _num(m.relative_humidity),
            'illuminance_lux': _num(m.illuminance), 'faults': {kv.key: kv.value for kv in m.faults},
            'valid': bool(m.valid), 'mission_state': m.mission_state}


def control_reply(rid, accepted: bool, state: str, message: str) -> dict:
    if accepted:
        return protocol.reply_object(rid, {'accepted': True, 'state': state, 'message': message})
    return protocol.reply_object(rid, error=(protocol.REFUSED, message))


class MissionBridge:
    """Requests to Mission Control's actions and services; ``answer(reply_object)`` and
    ``push(stream, data)`` are called (in the executor's thread) with what comes back."""

    def __init__(self, node, answer, push):
        from rclpy.action import ActionClient

        from kamanbare_interfaces.action import ClimbTo, Descend, Dismount, Inspect, Mount
        from kamanbare_interfaces.srv import MissionCommand, SetGait
        self.node, self.answer, self.push = node, answer, push
        self.types = {'climb_to': ClimbTo, 'descend': Descend, 'inspect': Inspect, 'mount': Mount,
                      'dismount': Dismount}
        self.actions = {n: ActionClient(node, t, f'mission/{n}') for n, t in self.types.items()}
        self.MissionCommand, self.SetGait = MissionCommand, SetGait
        deep = reliable(1000)     # bursts of requests
        self.control = node.create_client(MissionCommand, 'mission/control', qos_profile=deep)
        self.gait = node.create_client(SetGait, 'mission/set_gait', qos_profile=deep)

    def available(self) -> bool:
        return (self.control.service_is_ready() and self.gait.service_is_ready()
                and all(a.server_is_ready() for a in self.actions.values()))

    def request(self, rid, command: str, args: dict):
        try:
            if command in GOAL_COMMANDS:
                self._goal(rid, command, args)
            elif command == 'set_gait':
                req = self.SetGait.Request(gait=args['gait'], speed=float(args.get('speed') or 0.0))
                self._call(self.gait, req, lambda r: control_reply(rid, r.success, '', r.message))
            else:
                req = self.MissionCommand.Request(command=command)
                if args.get('height') is not None:
                    req.set_height, req.height = True, float(args['height'])
                self._call(self.control, req, lambda r: control_reply(rid, r.accepted, r.state, r.message))
        except Exception as e:  # noqa: BLE001 - the request is answered, the node goes on
            self.answer(protocol.reply_object(rid, error=(protocol.INTERNAL, f'{type(e).__name__}: {e}'[:300])))

    def _call(self, client, req, reply):
        if not client.service_is_ready():
            raise RuntimeError(f'{client.srv_name} not available')

        def done(f):
            try:
                self.answer(reply(f.result()))
            except Exception as e:  # noqa: BLE001
                self.answer(protocol.reply_object(None, error=(protocol.INTERNAL, str(e)[:300])))
        client.call_async(req).add_done_callback(done)

    def _goal(self, rid, command, args):
        goal = self.types[command].Goal()
        if 'height' in args:
            goal.height = float(args['height'])
        state = {'answered': False}
        gid = str(rid)

        def reply(obj):
            if not state['answered']:
                state['answered'] = True
                self.answer(obj)

        def on_feedback(msg):
            if not state['answered']:
                reply(goal_reply(rid, command, feedback=msg.feedback))
            else:
                self.push('goals', feedback_push(gid, command, msg.feedback))

        def on_result(f):
            try:
                res = f.result()
            except Exception as e:  # noqa: BLE001
                reply(protocol.reply_object(rid, error=(protocol.INTERNAL, f'no result: {e}'[:300])))
                return
            was_answered = state['answered']
            reply(goal_reply(rid, command, result=res.result, status=res.status))
            if was_answered or not str(res.result.message).startswith(REFUSED_PREFIX):
                self.push('goals', result_push(gid, command, res.status, res.result))

        def on_response(f):
            try:
                handle = f.result()
            except Exception as e:  # noqa: BLE001
                reply(protocol.reply_object(rid, error=(protocol.INTERNAL, f'goal request failed: {e}'[:300])))
                return
            if not handle.accepted:
                reply(protocol.reply_object(rid, error=(protocol.REFUSED, f'Mission Control rejected the {command} '
                                                        'goal')))
                return
            handle.get_result_async().add_done_callback(on_result)
        self.actions[command].send_goal_async(goal, feedback_callback=on_feedback).add_done_callback(on_response)
