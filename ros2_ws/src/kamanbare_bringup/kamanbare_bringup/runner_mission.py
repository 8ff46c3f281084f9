"""The scenario's mission, step by step, through Mission Control (without ROS).

A step is a Mission Control command (kamanbare_mission PROTOCOL.md) sent as a request object on
``mission/command``; it succeeds when Mission Control accepts it (``mission/reply``) and, if the step
has ``until``, when ``mission/status`` then shows one of those states (with at least
``inspections`` more inspection samples) within ``timeout`` sim seconds. A refused command, a fault
or a time-out fails the step; after a failure only the ``always`` steps (the safe ending: descend,
stop) still run. A step with ``target_tolerance`` (climb_to, descend) also needs Mission Control's
height estimate within that of its ``height``: Mission Control holds short of the target when
General Control reports a problem (support point not found, obstacle), and then the step is sent
again up to ``retries`` times before it fails. A request without any reply for ``resend_after`` sim
seconds (Mission Control was down: a restarted one resumes from its checkpoint but never saw the
request) is sent again with a new id, up to ``MAX_RESENDS`` times within the step's timeout; the
first reply to any of the step's ids decides.
"""

from __future__ import annotations

import json

MAX_RESENDS = 3


class MissionDriver:
    def __init__(self, steps: list, send, log=print, retry_delay: float = 2.0, resend_after: float = 5.0):
        """``send(request_json: str)`` publishes on mission/command; ``log(str)`` reports progress."""
        self.steps = steps
        self.send = send
        self.log = log
        self.index = 0
        self.phase = 'send'
        self.failed = False
        self.results: list = []
        self._id = 0
        self._sent_at = 0.0
        self._inspections0 = 0
        self._left = False
        self._pending: list = []
        self._reply_state = None
        self._tries = 0
        self._retry_at = 0.0
        self.retry_delay = retry_delay
        self.resend_after = resend_after
        self._ids: list = []              # the current step's request ids, in sending order
        self._last_send = 0.0
        self.status: dict | None = None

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

    def update(self, now: float, statuses: list, replies: dict):
        """Advance with the sim time, the Mission Control status dicts received since the last call (in
        order) and every reply so far (id -> reply dict)."""
        if statuses:
            self.status = statuses[-1]
            if self.phase in ('reply', 'until'):
                self._pending.extend(statuses)
        status = self.status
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
                self._id += 1
                self._sent_at = self._last_send = now
                self._ids = [f'run-{self._id}']
                self._inspections0 = int((status or {}).get('inspections') or 0)
                self._left = False
                self._pending = []
                self.send(json.dumps({'id': self._ids[-1], 'command': st.command, 'args': st.args}))
                self.log(f'{self.describe()}: sent')
                self.phase = 'reply'
                return
            if now - self._sent_at > st.timeout:
                self._finish(False, now, f'timed out after {st.timeout:g} s of sim time'
                             + (f' (state {status.get("state")}, height {float(status.get("height_m") or 0):.3f} m)'
                                if status else ''))
                continue
            if self.phase == 'reply':
                reply = next((replies[i] for i in self._ids if i in replies), None)
                if reply is None:
                    if now - self._last_send > self.resend_after and len(self._ids) <= MAX_RESENDS:
                        self._id += 1
                        self._ids.append(f'run-{self._id}')
                        self._last_send = now
                        self.send(json.dumps({'id': self._ids[-1], 'command': st.command, 'args': st.args}))
                        self.log(f'{self.describe()}: no reply within {self.resend_after:g} s of sim time: sent '
                                 f'again ({len(self._ids) - 1}/{MAX_RESENDS})')
                    return
                if 'error' in reply:
                    err = reply['error']
                    self._finish(False, now, f'refused: {err.get("message", err) if isinstance(err, dict) else err}')
                    continue
                if not st.until:
                    self._finish(True, now, (reply.get('result') or {}).get('message', 'accepted'))
                    continue
                self._reply_state = (reply.get('result') or {}).get('state')
                if self._reply_state in st.until and not st.inspections:
                    self._finish(True, now, f'{self._reply_state}')   # stop -> idle at once
                    continue
                self.phase = 'until'
            if self.phase == 'until':
                ended = False
                for s in self._pending:
                    state = s.get('state')
                    if state == 'fault' and 'fault' not in st.until:
                        self._finish(False, now, f'fault: {s.get("reason", "")}')
                        ended = True
                        break
                    if not self._left:
                        # statuses from before the command still show the old state: wait until the
                        # command's own state (or any state that does not end the step) shows up
                        self._left = state == self._reply_state or state not in st.until
                        if not self._left:
                            continue
                    more = int(s.get('inspections') or 0) - self._inspections0
                    if state in st.until and more >= st.inspections:
                        height = float(s.get('height_m') or 0)
                        target = st.args.get('height')
                        if st.target_tolerance is not None and target is not None \
                                and abs(height - float(target)) > st.target_tolerance:
                            # Mission Control stopped short (a General Control report holds it)
                            why = f'{state} at {height:.3f} m, target {float(target):g} m: {s.get("reason", "")}'
                            if self._tries < st.retries:
                                self._tries += 1
                                self.log(f'{self.describe()}: {why}; retrying ({self._tries}/{st.retries}) in '
                                         f'{self.retry_delay:g} s')
                                self.phase = 'send'
                                self._retry_at = now + self.retry_delay
                                ended = True
                                break
                            self._finish(False, now, why)
                            ended = True
                            break
                        self._finish(True, now, f'{state}' + (f', {more} inspection(s)' if st.inspections else '')
                                     + f', height {height:.3f} m' + (f' after {self._tries} retries' if self._tries
                                                                      else ''))
                        ended = True
                        break
                self._pending = []
                if ended:
                    continue
                return
