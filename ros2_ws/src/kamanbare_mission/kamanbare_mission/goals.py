"""Mission goals on top of the state machine, without ROS: what Mission Control's actions report.

A goal is one of the long-running commands (``climb_to``, ``descend``, ``inspect``, ``mount``,
``dismount``; kamanbare_interfaces' ClimbTo, Descend, Inspect, Mount, Dismount actions). The state
machine decides whether it starts (its refusal, with the reason, ends the goal at once); from then
on the goal is active while the mission stays in the command's state, and it ends:

* **succeeded** when the state machine reports the command's end as a success (the target height
  reached, a sample taken, the sequence finished);
* **aborted** when the mission leaves that state for anything else (a hold or a fault, a stop, a
  low battery, an inspection or a sequence that failed), with the state and its reason, or when a
  newer goal replaces it;
* **canceled** when a cancel was requested: climbing and descending then hold where they are,
  an inspection or a mount/dismount sequence stops (``CANCEL_COMMAND``).

Only one goal is active at a time, as the mission has one state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

from .state_machine import CLIMBING, DESCENDING, DISMOUNTING, INSPECTING, MOUNTING, MissionStateMachine, Outcome

ACTIVE_STATE = {'climb_to': CLIMBING, 'descend': DESCENDING, 'inspect': INSPECTING, 'mount': MOUNTING,
                'dismount': DISMOUNTING}
GOAL_COMMANDS = tuple(ACTIVE_STATE)
CANCEL_COMMAND = {'climb_to': 'hold', 'descend': 'hold', 'inspect': 'stop', 'mount': 'stop', 'dismount': 'stop'}
SUCCEEDED, ABORTED, CANCELED = 'succeeded', 'aborted', 'canceled'


@dataclass
class GoalEnd:
    status: str                 # SUCCEEDED, ABORTED or CANCELED
    message: str
    state: str                  # the mission state at the end
    height: float               # the estimated height at the end [m]; NaN when invalid
    elapsed: float              # since the goal started [s]

    @property
    def success(self) -> bool:
        return self.status == SUCCEEDED


@dataclass
class Goal:
    serial: int
    command: str
    args: dict
    started: float
    outcome: Outcome            # the state machine's answer when the goal started
    end: GoalEnd | None = None
    cancel_requested: bool = False
    _event_seq: int = 0

    @property
    def target(self) -> float | None:
        h = self.args.get('height')
        return None if h is None else float(h)

    @property
    def active(self) -> bool:
        return self.end is None


@dataclass
class GoalTracker:
    sm: MissionStateMachine
    goal: Goal | None = None    # the active goal, or the last one
    serial: int = 0
    ended: list = field(default_factory=list)    # goals ended since the caller last took them

    def begin(self, command: str, args: dict, outcome: Outcome, now: float) -> Goal:
        """A goal whose command the state machine has just answered with ``outcome``. A refusal ends it
        at once (aborted, with the reason); an accepted one replaces the goal active before it."""
        if command not in ACTIVE_STATE:
            raise ValueError(f'{command!r} is not a goal command (one of {GOAL_COMMANDS})')
        self.serial += 1
        goal = Goal(self.serial, command, dict(args), now, outcome, _event_seq=self.sm.goal_event[0])
        if not outcome.ok:
            self._end(goal, ABORTED, f'refused: {outcome.message}', now)
            return goal
        if self.goal is not None and self.goal.active:
            self._end(self.goal, ABORTED, f'superseded by {command} {_args_text(args)}'.rstrip(), now)
        self.goal = goal
        self.update(now)          # an instant end (nothing to do) shows at once
        return goal

    def cancel(self, goal: Goal) -> str | None:
        """The command that cancels ``goal`` (the caller runs it through the state machine), or None when
        it is not the active goal."""
        if goal is not self.goal or not goal.active:
            return None
        goal.cancel_requested = True
        return CANCEL_COMMAND[goal.command]

    def update(self, now: float) -> list:
        """Check the active goal against the state machine; returns (and keeps in ``ended``) the goals
        that ended since the last call."""
        g = self.goal
        if g is not None and g.active:
            seq, command, ok, message = self.sm.goal_event
            state = self.sm.state
            if seq > g._event_seq and command == g.command:
                g._event_seq = seq
                self._end(g, SUCCEEDED if ok else ABORTED, message, now)
            elif state != ACTIVE_STATE[g.command]:
                if g.cancel_requested:
                    self._end(g, CANCELED, f'canceled: {state} ({self.sm.reason})', now)
                else:
                    self._end(g, ABORTED, f'{state}: {self.sm.reason}', now)
            elif g.command in ('climb_to', 'descend') and self.sm.target_height != g.target:
                self._end(g, ABORTED, f'target changed to {self.sm.target_height} m', now)
        out, self.ended = self.ended, []
        return out

    def feedback(self, goal: Goal, now: float) -> dict:
        sm = self.sm
        height = sm.height if sm.height_valid else math.nan
        target = goal.target
        remaining = math.nan if target is None or not sm.height_valid else abs(target - sm.height)
        return {'state': sm.state, 'height': height, 'target_height': math.nan if target is None else target,
                'remaining': remaining, 'elapsed': now - goal.started}

    def _end(self, goal: Goal, status: str, message: str, now: float):
        sm = self.sm
        goal.end = GoalEnd(status, message, sm.state, sm.height if sm.height_valid else math.nan, now - goal.started)
        self.ended.append(goal)


def _args_text(args: dict) -> str:
    return ' '.join(f'{k}={v:g}' if isinstance(v, float) else f'{k}={v}' for k, v in args.items())
