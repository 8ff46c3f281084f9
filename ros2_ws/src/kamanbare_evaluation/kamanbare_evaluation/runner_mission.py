"""The scenario's mission, step by step, through Mission Control (without ROS), as an action client.

Like Nav2's simple commander: a step that is a long-running goal (``climb_to``, ``descend``,
``inspect``, ``mount``, ``dismount``) is sent as a goal of Mission Control's action
(kamanbare_interfaces ClimbTo, Descend, Inspect, Mount, Dismount) and ends with its result; the
other steps (``set_gait``, ``stop``, ``hold``, ``reset``) are service calls (``mission/set_gait``,
``mission/control``) and end with their response. The ``client`` does the talking
(:class:`kamanbare_evaluation.mission_client.RosMissionClient` over ROS,
:class:`LocalMissionClient` in process for the offline loop); this module only decides:

* a goal that succeeds ends the step (a step with ``target_tolerance`` also needs the final height
  within that of its ``height``); a rejected or refused goal, a fault, a cancel fail it, with
  Mission Control's reason;
* a climb or descent aborted while the mission *holds* (General Control reported a problem: a
  support point not found, an obstacle) is sent again after ``retry_delay`` up to ``retries``
  times before the step fails;
* a service step succeeds when accepted and, with ``until``, when the state it answers is one of
  those;
* a step still running after ``timeout`` sim seconds is canceled and fails; a request with no
  answer for ``resend_after`` sim seconds (Mission Control was down: a restarted one resumes from
  its checkpoint but never saw the request) is sent again, up to ``MAX_RESENDS`` times within the
  step's timeout; the first answer to any of them decides. So is a goal Mission Control accepted
  and then lost (it restarted: its action server went away before the result), once Mission
  Control is back (a resumed climb then takes the same goal again).

After a failure only the ``always`` steps (the safe ending: descend, stop) still run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

MAX_RESENDS = 3
RESUMED = 'resumed after a restart'          # Mission Control's status reason after a restart
GOAL_COMMANDS = ('climb_to', 'descend', 'inspect', 'mount', 'dismount')
SUCCEEDED, ABORTED, CANCELED, REJECTED = 'succeeded', 'aborted', 'canceled', 'rejected'


@dataclass(eq=False)        # one object per request (kept in sets)
class Call:
    """One goal or service request and what came back so far (the client fills it in)."""
    command: str
    args: dict
    sent_at: float
    accepted: bool | None = None      # None until the goal/service response arrives
    done: bool = False                # the result (a service: its response) is in
    status: str = ''                  # SUCCEEDED, ABORTED, CANCELED or REJECTED once done
    message: str = ''
    state: str = ''                   # the mission state at the answer / the end
    height: float = math.nan          # the estimated height at the end (goals)
    feedback: dict | None = None      # the last feedback (goals): state, height, ...
    cancel_sent: bool = False
    lost: bool = False                # accepted, then Mission Control went away before the result
    handle: object = field(default=None, repr=False)    # the client's own


class MissionDriver:
    def __init__(self, steps: list, client, log=print, retry_delay: float = 2.0, resend_after: float = 5.0):
        """``client.send_goal(command, args, now)`` / ``client.call(command, args, now)`` return a
        :class:`Call` the client updates; ``client.cancel(call)``; ``client.available(command)``
        whether Mission Control can take it now; ``log(str)`` reports progress."""
        self.steps = steps
        self.client = client
        self.log = log
        self.index = 0
        self.phase = 'send'
        self.failed = False
        self.results: list = []
        self.retry_delay = retry_delay
        self.resend_after = resend_after
        self.calls: list = []             # the current step's requests, in sending order
        self._sent_at = 0.0
        self._tries = 0
        self._retry_at = 0.0
        self.status: dict | None = None   # Mission Control's latest status (for the progress line)
        self._last_reason = ''

    @property
    def done(self) -> bool:
        return self.index >= len(self.steps)

    @property
    def current(self):
        return None if self.done else self.steps[self.index]

    def describe(self) -> str:
        if not self.steps:
            return 'no mission'
        if self.done:
            return f'mission {"failed" if self.failed else "done"}'
        st = self.steps[self.index]
        args = ' '.join(f'{v:g}' if isinstance(v, float) else str(v) for v in st.args.values())
        return f'step {self.index + 1}/{len(self.steps)} {st.command}{" " + args if args else ""}'

    def _finish(self, ok: bool, now: float, message: str):
        st = self.steps[self.index]
        self.results.append({'step': self.index + 1, 'command': st.command, 'args': st.args,
                             'ok': ok, 'sent_at': round(self._sent_at, 3), 'ended_at': round(now, 3),
                             'message': message})
        self.log(f'{self.describe()}: {"ok" if ok else "FAILED"} ({message})')
        if not ok:
            self.failed = True
        self.index += 1
        self.phase = 'send'
        self._tries = 0
        self.calls = []

    def _send(self, st, now: float):
        send = self.client.send_goal if st.command in GOAL_COMMANDS else self.client.call
        self.calls.append(send(st.command, dict(st.args), now))

    def update(self, now: float, statuses: list = ()):
        """Advance with the sim time and the Mission Control status dicts received since the last call."""
        if statuses:
            self.status = statuses[-1]
            # a restarted Mission Control (its status says it resumed) knows no goal of the old one
            for s in statuses:
                reason = str(s.get('reason', ''))
                resumed, self._last_reason = reason.startswith(RESUMED) and reason != self._last_reason, reason
                if resumed:
                    for c in self.calls:
                        if c.accepted and not c.done and float(s.get('stamp') or 0.0) >= c.sent_at:
                            c.lost = True
        while not self.done:
            st = self.steps[self.index]
            if self.phase == 'send':
                if now < self._retry_at:
                    return                      # let General Control finish what made Mission Control hold
                if self.failed and not st.always:
                    self.results.append({'step': self.index + 1, 'command': st.command, 'args': st.args,
                                         'ok': None, 'message': 'skipped after a failed step'})
                    self.index += 1
                    continue
                if self._tries == 0:
                    self._sent_at = now
                self.calls = []
                self._send(st, now)
                self.log(f'{self.describe()}: sent' + (' (a goal)' if st.command in GOAL_COMMANDS else ''))
                self.phase = 'wait'
                return
            call = next((c for c in self.calls if c.accepted is not None and not c.lost), None)
            if now - self._sent_at > st.timeout:
                if call is not None and call.accepted and not call.done and not call.cancel_sent:
                    call.cancel_sent = True
                    self.client.cancel(call)
                fb = (call.feedback if call is not None else None) or {}
                where = (f' (state {fb.get("state")}, height {float(fb.get("height", math.nan)):.3f} m)'
                         if fb else '')
                self._finish(False, now, f'timed out after {st.timeout:g} s of sim time{where}')
                continue
            if call is None:
                last = self.calls[-1]
                waited = now - last.sent_at > self.resend_after or last.lost
                if waited and len(self.calls) <= MAX_RESENDS and self.client.available(st.command):
                    self._send(st, now)
                    why = ('Mission Control lost the goal (restarted)' if last.lost else
                           f'no answer within {self.resend_after:g} s of sim time')
                    self.log(f'{self.describe()}: {why}: sent again ({len(self.calls) - 1}/{MAX_RESENDS})')
                return
            if not call.accepted:
                word = 'rejected' if st.command in GOAL_COMMANDS else 'refused'
                self._finish(False, now, f'{word}: {call.message}' if call.message else word)
                continue
            if not call.done:
                return
            if st.command not in GOAL_COMMANDS:
                if st.until and call.state not in st.until:
                    self._finish(False, now, f'{call.state}: {call.message}')
                else:
                    self._finish(True, now, call.message or call.state)
                continue
            self._goal_ended(st, call, now)

    def _goal_ended(self, st, call, now: float):
        target = st.args.get('height')
        tries = f' after {self._tries} retries' if self._tries else ''
        if call.status == SUCCEEDED:
            if st.target_tolerance is not None and target is not None and \
                    not abs(call.height - float(target)) <= st.target_tolerance:
                self._finish(False, now, f'{call.state} at {call.height:.3f} m, target {float(target):g} m: '
                             f'{call.message}')
                return
            at = f', height {call.height:.3f} m' if math.isfinite(call.height) else ''
            self._finish(True, now, f'{call.state}{at}{tries}: {call.message}')
            return
        if call.status == ABORTED and call.state == 'holding' and st.command in ('climb_to', 'descend') \
                and self._tries < st.retries:
            self._tries += 1
            self.log(f'{self.describe()}: {call.message} at {call.height:.3f} m; retrying '
                     f'({self._tries}/{st.retries}) in {self.retry_delay:g} s')
            self.phase = 'send'
            self._retry_at = now + self.retry_delay
            return
        self._finish(False, now, f'{call.status}: {call.message}')


class LocalMissionClient:
    """The driver's client for an in-process Mission Control (the offline loop's
    ``LocalMissionControl``: its ``command(request_json, now)``, ``replies`` and state machine ``sm``).
    Goals are tracked with kamanbare_mission's GoalTracker, the logic behind Mission Control's
    actions; call :meth:`update` after each Mission Control tick."""

    def __init__(self, mc):
        from kamanbare_mission.goals import GoalTracker
        self.mc = mc
        self.tracker = GoalTracker(mc.sm)
        self._id = 0
        self._goals: dict = {}            # goal serial -> Call

    def _command(self, command: str, args: dict, now: float):
        import json

        from kamanbare_mission.state_machine import Outcome
        self._id += 1
        rid = f'offline-{self._id}'
        self.mc.command(json.dumps({'id': rid, 'command': command, 'args': args}), now)
        reply = self.mc.replies.get(rid) or {}
        if 'error' in reply:
            return Outcome(False, self.mc.sm.state, str(reply['error'].get('message', reply['error'])))
        res = reply.get('result') or {}
        return Outcome(bool(res.get('accepted')), str(res.get('state', self.mc.sm.state)), str(res.get('message', '')))

    def call(self, command: str, args: dict, now: float) -> Call:
        out = self._command(command, args, now)
        c = Call(command, args, now, accepted=out.ok, done=True, message=out.message, state=out.state,
                 status=SUCCEEDED if out.ok else REJECTED)
        self.update(now)
        return c

    def send_goal(self, command: str, args: dict, now: float) -> Call:
        goal = self.tracker.begin(command, args, self._command(command, args, now), now)
        c = Call(command, args, now, accepted=True, handle=goal)
        self._goals[goal.serial] = c
        self.update(now)
        return c

    def available(self, command: str) -> bool:
        return True

    def cancel(self, call: Call):
        command = self.tracker.cancel(call.handle)
        if command is not None:
            self._command(command, {}, self.mc.now)

    def update(self, now: float):
        self.tracker.update(now)
        for serial, c in list(self._goals.items()):
            goal = c.handle
            if goal.active:
                c.feedback = self.tracker.feedback(goal, now)
                continue
            end = goal.end
            c.done, c.status, c.message, c.state, c.height = True, end.status, end.message, end.state, end.height
            del self._goals[serial]
