"""Mission Control's state machine, without ROS: commands, safety rules, targets.

States: idle, climbing, holding, inspecting, descending, fault. Times are seconds on any
monotonic clock the caller chooses (the node uses its ROS clock, so sim time under use_sim_time).

Rules (README.md of this package has the table):

* ``climb_to(h)`` from idle/holding/climbing/descending when h is above the estimated height,
  h <= max_height_m and the battery is not low -> climbing; the target reached -> holding.
* ``descend(h=0)`` from idle/holding/climbing/descending when h is below the height -> descending;
  reached -> idle on the ground (h <= tolerance) or holding above it.
* ``hold`` from climbing/descending -> holding. ``inspect`` from idle/holding -> inspecting, back to
  the state it came from when the sample (or its failure) arrives.
* ``stop`` is accepted in every state: velocity zero (General Control stands with every claw
  closed); -> idle, or stays in fault.
* ``descend`` is accepted in fault too when it is safe: the height estimate is valid (no fall) and
  no monitored source is silent (General Control and the boards are there to do it); the fault is
  then cleared and the robot descends (getting down is the safe ending of most faults: a low or
  critical battery, a support point not found).
* ``reset`` leaves fault for idle once no fault cause persists. ``reset(height=h)`` also restarts
  the height estimate at h; after a fall it is needed (the estimate is invalid until then).
* Safety: battery critical -> fault. Battery low -> ``low_battery_action``: 'descend' (default:
  get down to the ground while there is energy to do it) or 'hold'; climb_to refused while low.
  General Control ERROR report -> fault; WARN report (support point not found, obstacle) while
  moving -> holding. Silence of a monitored source beyond silence_timeout_s -> fault.
* ``mount`` from idle on the ground (``on_surface`` False; ``start_on_ground`` in the config) ->
  mounting: General Control's mount sequence walks the robot onto the bark in front (the node asks
  for it, ``transition_requested``); its end (``on_transition``) -> idle on the surface, or fault with
  General Control's report. Refused on the surface, in fault, inspecting or moving, battery low.
  ``dismount`` from idle/holding on the surface at the bottom (height within
  ``dismount_height_m``) -> dismounting -> idle on the ground. On the ground ``climb_to`` and
  ``descend`` are refused (mount first). ``stop`` while mounting or dismounting stops the sequence
  where it is (claws closed) -> idle. A low battery while mounting or dismounting lets the
  sequence finish (``climb_to`` is then refused while it stays low).
* Fall detected (``on_fall``, from the robot's own IMU and claw sensors) -> fault with the reason;
  the height estimate is marked invalid (``height_valid`` False, ``height_m`` None in the
  snapshot) until a ``reset`` gives the robot's height.
* A restarted Mission Control resumes from its checkpoint (:meth:`checkpoint` / :meth:`restore`):
  state, target, height estimate, gait and speed, faults; sources are timed from the restart (the
  silence before it is not theirs).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

from kamanbare_description.names import GAIT_NAMES

IDLE, CLIMBING, HOLDING, INSPECTING, DESCENDING, FAULT = (
    'idle', 'climbing', 'holding', 'inspecting', 'descending', 'fault')
MOUNTING, DISMOUNTING = 'mounting', 'dismounting'
STATES = (IDLE, CLIMBING, HOLDING, INSPECTING, DESCENDING, FAULT, MOUNTING, DISMOUNTING)
TRANSITIONS = (MOUNTING, DISMOUNTING)
MOVING = (CLIMBING, DESCENDING)
LOW_BATTERY_ACTIONS = ('descend', 'hold')


@dataclass
class MissionConfig:
    max_height_m: float = 30.0
    height_tolerance_m: float = 0.02
    speed_mps: float = 0.02
    max_speed_mps: float = 0.2
    gaits: tuple = GAIT_NAMES
    silence_timeout_s: float = 1.0
    startup_grace_s: float = 10.0
    monitored: tuple = ('general_control', 'actuators_control')
    battery_low_voltage: float = 10.8
    battery_critical_voltage: float = 10.2
    battery_low_fraction: float = 0.2
    battery_critical_fraction: float = 0.1
    battery_hysteresis_v: float = 0.3
    low_battery_action: str = 'descend'
    inspection_timeout_s: float = 5.0
    start_on_ground: bool = False       # the robot starts standing on the ground (mount before climbing)
    dismount_height_m: float = 0.05     # dismount only this near the ground (the height estimate)


@dataclass
class Outcome:
    ok: bool
    state: str
    message: str

    def as_dict(self):
        return {'accepted': self.ok, 'state': self.state, 'message': self.message}


@dataclass
class MissionStateMachine:
    config: MissionConfig
    now: float = 0.0
    state: str = IDLE
    reason: str = 'started'
    target_height: float | None = None
    height: float = 0.0
    gait: str = 'walk'
    speed: float = field(default=None)
    battery_voltage: float = math.nan
    battery_fraction: float = math.nan
    battery: str = 'unknown'            # unknown, ok, low, critical
    faults: dict = field(default_factory=dict)     # cause -> message, while in fault
    last_report: dict | None = None
    history: list = field(default_factory=list)
    _started: float | None = None
    _heard: dict = field(default_factory=dict)
    _silent: set = field(default_factory=set)
    _inspect_return: str = IDLE
    _inspect_deadline: float = 0.0
    inspection_requested: bool = False   # the node reads and clears this to start the sample
    height_valid: bool = True
    height_invalid_reason: str | None = None
    fall: dict | None = None            # the fall verdict (time, cause, reason), once one is reported
    height_restart: float | None = None  # the node reads and clears this: restart the height estimate there
    on_surface: bool = True             # on the bark (climbing possible) or on the ground (mount first)
    transition_requested: str | None = None   # 'mount' / 'dismount': the node reads and clears this
    transition_stop: bool = False        # the node reads and clears this: stop General Control's sequence
    # the last end of a goal-like command (goals.py): (sequence, command, ok, message)
    goal_event: tuple = (0, None, False, '')

    def __post_init__(self):
        if self.speed is None:
            self.speed = self.config.speed_mps
        if self.config.low_battery_action not in LOW_BATTERY_ACTIONS:
            raise ValueError(f'low_battery_action must be one of {LOW_BATTERY_ACTIONS}')
        self.on_surface = not self.config.start_on_ground

    # ---- helpers ---------------------------------------------------------------------------
    def _go(self, state: str, reason: str):
        if state != self.state or reason != self.reason:
            self.history.append({'t': round(self.now, 3), 'from': self.state, 'to': state, 'reason': reason})
            del self.history[:-20]
        self.state, self.reason = state, reason
        if state not in MOVING:
            self.target_height = None if state != INSPECTING else self.target_height

    def _ended(self, command: str, ok: bool, message: str):
        """A climb_to/descend target reached, an inspection or a mount/dismount sequence over."""
        self.goal_event = (self.goal_event[0] + 1, command, ok, message)

    def _fault(self, cause: str, message: str):
        self.faults[cause] = message
        self.inspection_requested = False
        self._go(FAULT, message)

    def velocity(self) -> float:
        """Forward speed reference for General Control [m/s]: + climbs, - descends, 0 stands."""
        if self.state == CLIMBING:
            return self.speed
        if self.state == DESCENDING:
            return -self.speed
        return 0.0

    def _refuse(self, message: str) -> Outcome:
        return Outcome(False, self.state, message)

    def _accept(self, message: str) -> Outcome:
        return Outcome(True, self.state, message)

    # ---- commands --------------------------------------------------------------------------
    def command(self, name: str, args: dict, now: float) -> Outcome:
        self.now = now
        handler = getattr(self, f'_cmd_{name}', None)
        if handler is None:
            return self._refuse(f'unknown command {name!r}')
        return handler(**args)

    def _cmd_climb_to(self, height: float) -> Outcome:
        tol = self.config.height_tolerance_m
        if self.state == FAULT:
            return self._refuse(f'in fault ({self.reason}): reset first')
        if self.state == INSPECTING:
            return self._refuse('inspection in progress: wait for it or stop')
        if self.state in TRANSITIONS:
            return self._refuse(f'{self.state}: wait for it to end or stop')
        if not self.on_surface:
            return self._refuse('on the ground: mount first')
        if self.battery in ('low', 'critical'):
            return self._refuse(f'battery {self.battery} ({self.battery_voltage:.2f} V): climbing refused')
        if height > self.config.max_height_m:
            return self._refuse(f'target {height:g} m above max_height_m {self.config.max_height_m:g} m')
        if height <= self.height + tol:
            return self._refuse(f'target {height:g} m is not above the estimated height {self.height:.3f} m: '
                                'use descend')
        self.target_height = height
        self._go(CLIMBING, f'climb_to {height:g} m')
        return self._accept(f'climbing to {height:g} m from {self.height:.3f} m')

    def _cmd_descend(self, height: float = 0.0) -> Outcome:
        tol = self.config.height_tolerance_m
        if self.state == FAULT:
            unsafe = [f'{c} silent' for c in sorted(self._silent)]
            if not self.height_valid:
                unsafe.append(f'height estimate invalid ({self.height_invalid_reason})')
            if unsafe:
                return self._refuse(f'in fault ({self.reason}); descending is not safe: {", ".join(unsafe)}: '
                                    'reset first')
            if height >= self.height - tol:
                return self._refuse(f'target {height:g} m is not below the estimated height {self.height:.3f} m')
            cleared = '; '.join(self.faults.values()) or self.reason
            self.faults.clear()
            self.target_height = height
            self._go(DESCENDING, f'descend to {height:g} m from fault ({cleared})'[:300])
            return self._accept(f'fault cleared to descend: descending to {height:g} m from {self.height:.3f} m')
        if self.state == INSPECTING:
            return self._refuse('inspection in progress: wait for it or stop')
        if self.state in TRANSITIONS:
            return self._refuse(f'{self.state}: wait for it to end or stop')
        if not self.on_surface:
            return self._refuse('on the ground: nothing to descend')
        if height >= self.height - tol:
            return self._refuse(f'target {height:g} m is not below the estimated height {self.height:.3f} m')
        self.target_height = height
        self._go(DESCENDING, f'descend to {height:g} m')
        return self._accept(f'descending to {height:g} m from {self.height:.3f} m')

    def _cmd_hold(self) -> Outcome:
        if self.state in MOVING:
            self._go(HOLDING, 'hold command')
            return self._accept(f'holding at {self.height:.3f} m')
        if self.state == HOLDING:
            return self._refuse('already holding')
        if self.state == IDLE:
            return self._refuse('no mission to hold: idle')
        return self._refuse(f'cannot hold while {self.state}' + (f' ({self.reason})' if self.state == FAULT else ''))

    def _cmd_inspect(self) -> Outcome:
        if self.state in (IDLE, HOLDING):
            self._inspect_return = self.state
            self._inspect_deadline = self.now + self.config.inspection_timeout_s
            self.inspection_requested = True
            self._go(INSPECTING, 'inspect command')
            return self._accept('sampling')
        if self.state in MOVING:
            return self._refuse(f'{self.state}: hold first, the robot samples standing still')
        if self.state == INSPECTING:
            return self._refuse('inspection already in progress')
        return self._refuse(f'in fault ({self.reason}): reset first')

    def _cmd_mount(self) -> Outcome:
        if self.state == FAULT:
            return self._refuse(f'in fault ({self.reason}): reset first')
        if self.on_surface:
            return self._refuse('already on the surface: mount starts on the ground in front of it')
        if self.state != IDLE:
            return self._refuse(f'mount needs the robot standing on the ground (idle), not {self.state}')
        if self.battery in ('low', 'critical'):
            return self._refuse(f'battery {self.battery} ({self.battery_voltage:.2f} V): mounting refused')
        self.transition_requested = 'mount'
        self._go(MOUNTING, 'mount command')
        return self._accept('mounting the surface in front')

    def _cmd_dismount(self) -> Outcome:
        if self.state == FAULT:
            return self._refuse(f'in fault ({self.reason}): reset first')
        if not self.on_surface:
            return self._refuse('already on the ground')
        if self.state not in (IDLE, HOLDING):
            return self._refuse(f'dismount needs the robot standing (idle or holding), not {self.state}')
        if self.height > self.config.dismount_height_m:
            return self._refuse(f'estimated height {self.height:.3f} m: descend to the ground first '
                                f'(dismount within {self.config.dismount_height_m:g} m)')
        self.transition_requested = 'dismount'
        self._go(DISMOUNTING, 'dismount command')
        return self._accept('stepping down onto the ground')

    def on_transition(self, kind: str, ok: bool, message: str, now: float):
        """General Control's mount or dismount sequence has ended (``ok``) or stopped (with why)."""
        self.now = now
        want = MOUNTING if kind == 'mount' else DISMOUNTING
        if self.state != want:
            return
        if ok:
            self.on_surface = kind == 'mount'
            self.height, self.height_restart = 0.0, 0.0   # heights count from where the robot got on (off)
            self._go(IDLE, f'{kind}ed: {message}' if message else f'{kind}ed')
            self._ended(kind, True, self.reason)
        else:
            self._fault('general_control', f'general_control: {kind} failed: {message}')
            self._ended(kind, False, self.reason)

    def _cmd_stop(self) -> Outcome:
        self.inspection_requested = False
        if self.state in TRANSITIONS:
            self.transition_stop = True
        if self.state == FAULT:
            return self._accept(f'standing still; still in fault ({self.reason})')
        self._go(IDLE, 'stop command')
        return self._accept('standing still, all claws closed')

    def _cmd_reset(self, height: float | None = None) -> Outcome:
        if self.state != FAULT:
            return self._refuse(f'not in fault ({self.state})')
        persisting = [f'{c} silent' for c in sorted(self._silent)]
        if self.battery == 'critical':
            persisting.append('battery critical')
        if persisting:
            return self._refuse('fault cause persists: ' + ', '.join(persisting))
        if height is None and not self.height_valid:
            return self._refuse(f'the height estimate is invalid ({self.height_invalid_reason}): reset with the '
                                "robot's height, e.g. args {\"height\": 0} when it is on the ground")
        self.faults.clear()
        if height is not None:
            self.height, self.height_restart = float(height), float(height)
            self.height_valid, self.height_invalid_reason, self.fall = True, None, None
            self._go(IDLE, f'reset command, height estimate restarted at {height:g} m')
            return self._accept(f'fault cleared; height estimate restarted at {height:g} m')
        self._go(IDLE, 'reset command')
        return self._accept('fault cleared')

    def precheck_set_gait(self, gait: str, speed: float | None = None) -> str | None:
        """Why set_gait would be refused now, or None. A gait change needs the robot standing."""
        if gait not in self.config.gaits:
            return f'gait {gait!r} not available (have {list(self.config.gaits)})'
        if speed is not None and not (0.0 < speed <= self.config.max_speed_mps):
            return f'speed {speed:g} m/s outside (0, {self.config.max_speed_mps:g}]'
        if gait != self.gait and self.state not in (IDLE, HOLDING):
            return f'changing the gait needs the robot standing (idle or holding), not {self.state}'
        return None

    def _cmd_set_gait(self, gait: str, speed: float | None = None) -> Outcome:
        refusal = self.precheck_set_gait(gait, speed)
        if refusal:
            return self._refuse(refusal)
        if speed is not None:
            self.speed = float(speed)
        self.gait = gait
        return self._accept(f'gait {gait} at {self.speed:g} m/s')

    def gait_applied(self, gait: str, speed: float | None = None):
        """General Control has switched to ``gait`` (it is the truth, whatever the state meanwhile)."""
        self.gait = gait
        if speed is not None:
            self.speed = float(speed)

    # ---- inputs ----------------------------------------------------------------------------
    def heard(self, source: str, now: float):
        self._heard[source] = now
        if source in self._silent:
            self._silent.discard(source)

    def on_report(self, level: int, message: str, now: float):
        """A General Control report from /diagnostics: 1 WARN, 2 ERROR (0 OK is ignored)."""
        self.now = now
        if level not in (1, 2):
            return
        self.last_report = {'t': round(now, 3), 'level': 'ERROR' if level == 2 else 'WARN', 'message': message}
        if level == 2:
            if self.state != FAULT or 'general_control' not in self.faults:
                self._fault('general_control', f'general_control: {message}')
        elif self.state in MOVING:
            self._go(HOLDING, f'general_control: {message}')

    def on_battery(self, voltage: float, fraction: float, now: float):
        self.now = now
        c = self.config
        self.battery_voltage, self.battery_fraction = voltage, fraction
        v_ok = math.isfinite(voltage)
        f_ok = math.isfinite(fraction)
        critical = ((v_ok and c.battery_critical_voltage > 0 and voltage < c.battery_critical_voltage)
                    or (f_ok and c.battery_critical_fraction > 0 and fraction < c.battery_critical_fraction))
        low = ((v_ok and c.battery_low_voltage > 0 and voltage < c.battery_low_voltage)
               or (f_ok and c.battery_low_fraction > 0 and fraction < c.battery_low_fraction))
        # hysteresis: once low, stays low until the voltage is clearly back up
        if self.battery in ('low', 'critical') and not low and v_ok and c.battery_low_voltage > 0:
            low = voltage < c.battery_low_voltage + c.battery_hysteresis_v
        before = self.battery
        self.battery = 'critical' if critical else 'low' if low else 'ok' if (v_ok or f_ok) else 'unknown'
        if self.battery == 'critical' and before != 'critical':
            self._fault('battery', f'battery critical: {voltage:.2f} V')
        elif self.battery == 'low' and before not in ('low', 'critical'):
            self._act_low_battery(voltage)

    def _act_low_battery(self, voltage: float):
        reason = f'battery low ({voltage:.2f} V)'
        if self.state in (FAULT, *TRANSITIONS):
            # mounting/dismounting: the sequence finishes (stopping half on the bark is worse); climb_to is
            # then refused while the battery stays low
            return
        if self.config.low_battery_action == 'hold':
            if self.state in MOVING:
                self._go(HOLDING, reason + ': holding')
            return
        if self.height > self.config.height_tolerance_m:
            if self.state == INSPECTING:
                self.inspection_requested = False
            self.target_height = 0.0
            self._go(DESCENDING, reason + ': descending to the ground')
        elif self.state in MOVING:
            self._go(IDLE, reason + ': on the ground')

    def on_fall(self, reason: str, now: float, verdict: dict | None = None):
        """A fall detected from the robot's own sensors: fault, motion stops, the height estimate is invalid."""
        self.now = now
        self.inspection_requested = False
        if self.height_valid:
            self.height_valid = False
            self.height_invalid_reason = reason
        self.fall = {'t': round(now, 3), 'reason': reason, **(verdict or {})}
        self._fault('fall', reason)

    def inspection_done(self, ok: bool, message: str, now: float):
        self.now = now
        if self.state == INSPECTING:
            self._go(self._inspect_return, ('inspection done' if ok else 'inspection failed') + f': {message}'[:200])
            self._ended('inspect', ok, self.reason)

    def tick(self, now: float, height: float | None = None):
        """Advance time: silence checks, inspection timeout, targets reached."""
        self.now = now
        if self._started is None:
            self._started = now
        if height is not None and self.height_valid:
            self.height = height
        c = self.config
        for source in c.monitored:
            last = self._heard.get(source)
            if last is None:
                silent_for = now - self._started
                limit = max(c.startup_grace_s, c.silence_timeout_s)
            else:
                silent_for = now - last
                limit = c.silence_timeout_s
            if silent_for > limit and source not in self._silent:
                self._silent.add(source)
                what = 'never heard' if last is None else 'silent'
                self._fault(f'{source} silent', f'{source} {what} for {silent_for:.1f} s (timeout {limit:g} s)')
        if self.state == INSPECTING and now > self._inspect_deadline:
            self.inspection_done(False, 'no sample within inspection_timeout_s', now)
        tol = c.height_tolerance_m
        if self.state == CLIMBING and self.target_height is not None and self.height >= self.target_height - tol:
            self._go(HOLDING, f'reached {self.target_height:g} m')
            self._ended('climb_to', True, f'{self.reason} (estimated {self.height:.3f} m)')
        elif self.state == DESCENDING and self.target_height is not None and self.height <= self.target_height + tol:
            if self.target_height <= tol:
                self._go(IDLE, 'on the ground')
            else:
                self._go(HOLDING, f'reached {self.target_height:g} m')
            self._ended('descend', True, f'{self.reason} (estimated {self.height:.3f} m)')

    CHECKPOINT_KEYS = ('state', 'reason', 'target_height', 'height', 'gait', 'speed', 'faults', 'height_valid',
                       'height_invalid_reason', 'fall', 'history')

    def checkpoint(self) -> dict:
        """What a restarted Mission Control needs to go on (JSON-able)."""
        out = {k: getattr(self, k) for k in self.CHECKPOINT_KEYS}
        out.update(t=self.now, inspect_return=self._inspect_return)
        return out

    def restore(self, cp: dict, now: float) -> str:
        """Go on from a checkpoint at time ``now``; returns what was restored (one line). Sources are
        timed from now. An inspection in progress comes back as the state it came from (its sample
        request died with the old process). ValueError for a checkpoint that is not one."""
        state = cp.get('state')
        if state not in STATES:
            raise ValueError(f'checkpoint state {state!r} is not one of {STATES}')
        height = cp.get('height')
        if not (isinstance(height, (int, float)) and math.isfinite(height)):
            raise ValueError(f'checkpoint height {height!r} is not a number')
        target = cp.get('target_height')
        if target is not None and not (isinstance(target, (int, float)) and math.isfinite(target)):
            raise ValueError(f'checkpoint target {target!r} is not a number')
        gait, speed = cp.get('gait', self.gait), cp.get('speed', self.speed)
        if gait not in self.config.gaits or not (isinstance(speed, (int, float)) and
                                                 0 < speed <= self.config.max_speed_mps):
            raise ValueError(f'checkpoint gait {gait!r} / speed {speed!r} not valid')
        self.now = now
        self._started, self._heard, self._silent = now, {}, set()
        if state == INSPECTING:
            state = cp.get('inspect_return') if cp.get('inspect_return') in (IDLE, HOLDING) else IDLE
        self.height, self.target_height = float(height), (None if target is None else float(target))
        self.gait, self.speed = gait, float(speed)
        self.height_valid = bool(cp.get('height_valid', True))
        self.height_invalid_reason = cp.get('height_invalid_reason')
        self.fall = cp.get('fall') if isinstance(cp.get('fall'), dict) else None
        faults = cp.get('faults') if isinstance(cp.get('faults'), dict) else {}
        # silence faults belonged to the old process's view; a restarted one times its sources afresh
        self.faults = {str(k): str(v) for k, v in faults.items() if not str(k).endswith(' silent')}
        if isinstance(cp.get('history'), list):
            self.history = [h for h in cp['history'] if isinstance(h, dict)][-20:]
        if state == FAULT and not self.faults:
            state = HOLDING if self.height > self.config.height_tolerance_m else IDLE
        if state in MOVING and self.target_height is None:
            state = HOLDING
        self.state = state
        self._go(state, f'resumed after a restart ({cp.get("reason", "")})'[:300])
        return f'{state} at {self.height:.3f} m' + ('' if self.target_height is None
                                                     else f', target {self.target_height:g} m')

    def snapshot(self) -> dict:
        return {
            'state': self.state, 'reason': self.reason, 'target_height_m': self.target_height,
            'height_m': self.height if self.height_valid else None, 'height_valid': self.height_valid,
            'height_invalid_reason': self.height_invalid_reason, 'height_last_valid_m': self.height,
            'fall': self.fall, 'velocity_mps': self.velocity(), 'gait': self.gait, 'speed_mps': self.speed,
            'battery': {'status': self.battery, 'voltage': self.battery_voltage, 'fraction': self.battery_fraction},
            'faults': dict(self.faults), 'silent': sorted(self._silent), 'last_report': self.last_report,
            'heard_age_s': {s: (None if s not in self._heard else round(self.now - self._heard[s], 3))
                            for s in self.config.monitored},
            'history': list(self.history[-5:]), 'on_surface': self.on_surface,
        }
