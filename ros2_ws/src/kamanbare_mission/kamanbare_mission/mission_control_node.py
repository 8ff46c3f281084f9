"""Mission Control node: the state machine of :mod:`kamanbare_mission.state_machine` wired to ROS.

The long-running commands are actions (``mission/climb_to``, ``mission/descend``, ``mission/inspect``,
``mission/mount``, ``mission/dismount``; :mod:`kamanbare_mission.mission_actions`), the others the
``mission/control`` and ``mission/set_gait`` services (kamanbare_interfaces). For scripts, commands
also arrive as JSON on ``mission/command`` (std_msgs/String, the protocol's request format,
validated again here by :func:`kamanbare_mission.protocol.parse_request`), answered on
``mission/reply``; the no-argument commands are also std_srvs/Trigger services. The status is
kept on the latched ``mission/status`` topic (kamanbare_interfaces/MissionStatus), on /diagnostics and
behind ``mission/get_status`` (JSON, with the fall detector's figures).
README.md of this package lists every topic and parameter.

Edge checks (counted and reported as ``mission_control: inputs``, kamanbare_general_control's
input_guard): a battery reading that is not physically possible (voltage <= 0 or above
``battery_max_voltage``, percentage outside [0, 1]) is rejected, so a stray -5 V message cannot fault
the mission, and more than one publisher on ``battery`` is reported (a plausible spoofed reading is
still taken: the DDS domain is trusted); IMU readings that are not finite, oversized joint_states,
/diagnostics arrays and inspection samples (more than 64 faults) are rejected. ``stop`` and ``hold``
jump the queue of mission/command: every message queued when one is handled is taken at once (up to
200), stop/hold run first and the work
queued before them is superseded (protocol.queue_plan).

Restarts: with ``checkpoint_file`` set (the graph file puts it in the run folder) the state, target,
height estimate, gait and faults are written there on every change and once a second; a restarted
Mission Control resumes from it instead of starting idle at height 0. Sources are timed from the
first tick of sim time (a message before /clock is not counted as heard at time 0), and General
Control's "cmd_vel timed out" report, the effect of Mission Control's own absence, is not taken as
a gait problem.
"""

from __future__ import annotations

import json
import math
import os
import pathlib

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Twist
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from sensor_msgs.msg import BatteryState, Imu, JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from kamanbare_common.diagnostics import array, level_of, status
from kamanbare_common.node import StartError, run_node
from kamanbare_common.params import declare
from kamanbare_common.qos import LATCHED, SENSOR_DATA, reliable, sensor_data
from kamanbare_common.stamps import now_sec as seconds
from kamanbare_description.names import CLAWS
from kamanbare_general_control.input_guard import guard_node, oversized
from kamanbare_interfaces.msg import InspectionSample, MissionStatus
from kamanbare_interfaces.srv import TakeSample

from . import protocol, status_msg
from .fall_detect import PARAM_DOC as FALL_PARAM_DOC
from .fall_detect import FallDetector, FallParams, tilt_deg
from .mission_actions import MissionActions
from .mission_bridge import sample_dict
from .odometry import GaitOdometry
from .state_machine import FAULT, HOLDING, LOW_BATTERY_ACTIONS, MissionConfig, MissionStateMachine, Outcome

MONITORED = ('general_control', 'actuators_control')


class MissionControl(Node):
    def __init__(self):
        super().__init__('mission_control')
        self.guard = guard_node(self)     # inputs rejected are counted; a callback error never ends the node
        p = lambda *a, **k: declare(self, *a, **k)
        self.rate_hz = p('rate_hz', 20.0, 'cmd_vel publication and state machine rate [Hz]', 1.0, 200.0)
        status_hz = p('status_rate_hz', 2.0, 'mission/status publication rate (also on every change) [Hz]',
                      0.1, 50.0)
        action = p('low_battery_action', 'descend', f'what a low battery does: one of {list(LOW_BATTERY_ACTIONS)}',
                   choices=tuple(LOW_BATTERY_ACTIONS))
        cfg = MissionConfig(
            max_height_m=p('max_height_m', 30.0, 'highest climb_to target accepted [m]', 0.1, protocol.MAX_HEIGHT_M),
            height_tolerance_m=p('height_tolerance_m', 0.02, 'a target is reached within this [m]', 0.001, 1.0),
            speed_mps=p('speed_mps', 0.02, 'climbing/descending speed sent on cmd_vel [m/s]', 0.001,
                        protocol.MAX_SPEED_MPS),
            max_speed_mps=p('max_speed_mps', 0.2, 'highest speed set_gait accepts [m/s]', 0.001,
                            protocol.MAX_SPEED_MPS),
            silence_timeout_s=p('silence_timeout_s', 1.0, 'general/actuators control silent this long -> fault [s]',
                                0.05, 600.0),
            startup_grace_s=p('startup_grace_s', 10.0, 'time allowed for them to appear at start [s]', 0.0, 600.0),
            battery_low_voltage=p('battery_low_voltage', 10.8, 'below this the battery is low [V] (0 = off)',
                                  0.0, 1000.0),
            battery_critical_voltage=p('battery_critical_voltage', 10.2,
                                       'below this the battery is critical -> fault [V] (0 = off)', 0.0, 1000.0),
            battery_low_fraction=p('battery_low_fraction', 0.2, 'BatteryState.percentage below this is low (0 = off)',
                                   0.0, 1.0),
            battery_critical_fraction=p('battery_critical_fraction', 0.1,
                                        'percentage below this is critical (0 = off)', 0.0, 1.0),
            battery_hysteresis_v=p('battery_hysteresis_v', 0.3, 'low clears only this far above the threshold [V]',
                                   0.0, 100.0),
            low_battery_action=action,
            inspection_timeout_s=p('inspection_timeout_s', 5.0, 'an inspection without a sample fails after [s]',
                                   0.1, 600.0),
            start_on_ground=p('start_on_ground', False, 'the robot starts on the ground in front of the surface: '
                              'mount before climbing'),
            dismount_height_m=p('dismount_height_m', 0.05, 'dismount only this near the ground [m]', 0.0, 10.0),
            monitored=MONITORED)
        self.sm = MissionStateMachine(cfg)
        self.dismount_max_tilt = p('dismount_max_tilt_deg', 20.0, 'a dismount counts as done only with the body '
                                   'this level or better (the imu\'s gravity against the body normal) [deg]', 0.0, 90.0)
        self._gravity = None            # low-passed imu acceleration (body frame): the body's attitude at rest
        self.service_wait_s = p('service_wait_s', 5.0, "how long a mount or dismount waits for General Control's "
                                'service to be there before it fails [s]', 0.0, 120.0)
        self._transition_asked: dict = {}   # kind -> first time it was asked for while the service was missing
        self.battery_max_voltage = p('battery_max_voltage', 30.0, 'a battery reading above this is not possible: '
                                     'rejected [V] (the robot\'s battery is a 3-cell LiPo, 12.6 V full)', 1.0, 1000.0)
        checkpoint = p('checkpoint_file', '', 'state and height estimate kept here for a restart to resume '
                       "from ('' = none)")
        self.checkpoint_path = pathlib.Path(checkpoint) if checkpoint else None
        self._resume = self._read_checkpoint()
        self.gait_timeout_s = p('gait_timeout_s', 1.5, 'General Control must confirm a gait change within this [s] '
                                '(keep it below communication mission_timeout_s)', 0.05, 60.0)
        self.odometry = GaitOdometry(
            claw_support_max_rad=p('claw_support_max_rad', 0.7,
                                   'a leg supports while its claw is at or below this opening [rad]', 0.0, 3.2),
            surface_pitch_rad=p('surface_pitch_rad', math.pi / 2, 'climbed surface inclination (pi/2 vertical)',
                                -math.pi / 2, math.pi / 2),
            initial_height_m=p('initial_height_m', 0.0, 'height at start [m]', -10.0, 100.0))
        self.joints: dict = {}
        self.last_inspection = None
        self.requested_sample = None     # the sample of the last inspect command (inspection/sample_now's answer)
        self.inspections = 0
        self.pub_cmd = self.create_publisher(Twist, 'cmd_vel', 10)
        self.pub_height = self.create_publisher(PointStamped, 'mission/height', 10)
        self.pub_status = self.create_publisher(MissionStatus, 'mission/status', LATCHED)
        self.pub_reply = self.create_publisher(String, 'mission/reply', reliable(1000))
        self.pub_inspection = self.create_publisher(InspectionSample, 'mission/inspection', 50)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.cmd_sub = self.create_subscription(String, 'mission/command', self._on_command, reliable(1000))
        self.create_subscription(JointState, 'joint_states', self._on_joints, SENSOR_DATA)
        # general_control is heard by its /diagnostics (a few per second), actuators_control by its
        # joint_states (taken for the odometry anyway) and /diagnostics
        self.create_subscription(BatteryState, 'battery', self._on_battery, SENSOR_DATA)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)
        self.create_subscription(InspectionSample, 'inspection/sample', self._on_sample, 50)
        self.sample_client = self.create_client(TakeSample, 'inspection/sample_now')
        self.gait_client = self.create_client(SetParameters, 'general_control/set_parameters')
        self.mount_client = self.create_client(SetBool, 'general_control/mount')
        self.dismount_client = self.create_client(SetBool, 'general_control/dismount')
        self.create_service(Trigger, 'mission/get_status', self._srv_status)
        for name in ('stop', 'hold', 'inspect', 'descend', 'reset'):
            self.create_service(Trigger, f'mission/{name}', lambda req, resp, n=name: self._srv_command(n, resp))
        self.transition_stage = ''       # General Control's last 'general_control: mount' message
        self.actions = MissionActions(self, p('feedback_rate_hz', 5.0, 'action feedback rate [Hz]', 0.1, 100.0))
        self.create_timer(1.0 / self.rate_hz, self._on_tick)
        self.create_timer(1.0 / status_hz, self._publish_status)
        self.create_timer(1.0, self._publish_diagnostics)
        self._setup_fall_detection()
        self._publish_status()
        self.get_logger().info(f'mission control ready (low battery -> {action})')

    # ---- inputs ----------------------------------------------------------------------------
    def _read_checkpoint(self):
        if self.checkpoint_path is None or not self.checkpoint_path.is_file():
            return None
        try:
            if self.checkpoint_path.stat().st_size > 1 << 20:
                raise ValueError('larger than 1 MiB')
            cp = json.loads(self.checkpoint_path.read_text())
            if not isinstance(cp, dict):
                raise ValueError('not a JSON object')
            return cp
        except (OSError, ValueError, RecursionError) as e:
            self.get_logger().error(f'checkpoint {self.checkpoint_path}: unreadable ({e}): starting afresh')
            return None

    def _write_checkpoint(self):
        if self.checkpoint_path is None or self._resume is not None:
            return
        cp = self.sm.checkpoint()
        cp['odometry_height_m'] = self.odometry.height_m
        tmp = self.checkpoint_path.with_name(self.checkpoint_path.name + '.tmp')
        try:
            tmp.write_text(json.dumps(protocol.sanitize(cp), allow_nan=False))
            os.replace(tmp, self.checkpoint_path)          # atomic: a kill never leaves half a checkpoint
        except (OSError, ValueError) as e:
            self.get_logger().warning(f'checkpoint {self.checkpoint_path}: not written: {e}',
                                      throttle_duration_sec=10.0)

    def _apply_resume(self, now: float):
        cp, self._resume = self._resume, None
        t = cp.get('t')
        if not isinstance(t, (int, float)) or t > now + 1.0:
            self.get_logger().warning(f'checkpoint from t={t} s is not of this run (now {now:.1f} s): ignored')
            return
        try:
            what = self.sm.restore(cp, now)
        except ValueError as e:
            self.get_logger().error(f'checkpoint not restored: {e}')
            return
        self.odometry.restart(self.sm.height)
        self.get_logger().info(f'resumed from the checkpoint of t={t:.2f} s: {what}')
        self._publish_status()
        self._write_checkpoint()

    def _time_started(self) -> bool:
        return self.get_clock().now().nanoseconds != 0

    def _on_joints(self, msg):
        why = oversized(msg)
        if why:
            self.guard.reject('topic joint_states', why)
            return
        if not self._time_started():
            return              # use_sim_time before /clock: heard 'at 0' would read as a long silence
        now = seconds(self)
        self.sm.heard('actuators_control', now)
        self.joints = {n: float(x) for n, x in zip(msg.name, msg.position)}
        # a mount or dismount sequence moves the legs its own way: not counted as climbing
        self.odometry.update(msg.name, msg.position, count=self.sm.state not in ('mounting', 'dismounting'))
        self._fall_claws(msg)

    def _on_battery(self, msg):
        v, f = float(msg.voltage), float(msg.percentage)
        if (math.isfinite(v) and not 0.0 < v <= self.battery_max_voltage) or (math.isfinite(f) and not 0.0 <= f <= 1.0):
            self.guard.reject('topic battery', f'{v:g} V, percentage {f:g}: not a possible reading '
                              f'(0 < V <= {self.battery_max_voltage:g}, 0 <= percentage <= 1)')
            return
        self._after(lambda now: self.sm.on_battery(v, f, now))

    def _on_diagnostics(self, msg):
        if len(msg.status) > 64:
            self.guard.reject('topic /diagnostics', f'{len(msg.status)} statuses in one array (at most 64)')
            return
        if not self._time_started():
            return
        now = seconds(self)
        for s in msg.status:
            if s.name.endswith(': inputs') or s.message.startswith('cmd_vel timed out'):
                # input rejections are not a gait report; a cmd_vel timeout is Mission Control's own absence
                for source in MONITORED:
                    if s.name.startswith(source + ':'):
                        self.sm.heard(source, now)
                continue
            for source in MONITORED:
                if s.name == source or s.name.startswith(source + ':'):
                    self.sm.heard(source, now)
            if s.name == 'general_control: mount':
                self.transition_stage = s.message
            if s.name == 'general_control: mount' and level_of(s) == 0 and s.message.startswith('mounted'):
                self._after(lambda t, m=s.message: self.sm.on_transition('mount', True, m, t))
            if (s.name == 'general_control: mount' and level_of(s) == 0 and s.message.startswith('dismounted')
                    and self.sm.state == 'dismounting'):
                tilt = self._tilt_deg()
                if tilt is not None and tilt > self.dismount_max_tilt:
                    # General Control's sequence ran to its end, but the body is not standing level
                    why = (f'the sequence ended with the body {tilt:.0f} deg from level (imu): not standing on the '
                           f'ground')
                    self._after(lambda t, w=why: self.sm.on_transition('dismount', False, w, t))
                else:
                    self._after(lambda t, m=s.message: self.sm.on_transition('dismount', True, m, t))
            if s.name == 'general_control' or s.name.startswith('general_control:'):
                level = level_of(s)
                if level in (1, 2):
                    part = s.name[len('general_control'):].lstrip(': ')     # the state machine adds the source
                    text = f'{part}: {s.message}' if part else s.message
                    self._after(lambda t, lv=level, m=text: self.sm.on_report(lv, m, t))

    def _on_sample(self, msg):
        if len(msg.faults) > 64:
            self.guard.reject('topic inspection/sample', f'{len(msg.faults)} faults in one sample (at most 64)')
            return
        msg.mission_state = self.sm.state
        self.last_inspection = sample_dict(msg)
        self.inspections += 1
        self.pub_inspection.publish(msg)

    MAX_DRAIN = 200       # messages taken from the queue at once (each at most 64 requests)

    def _drain_commands(self) -> list:
        """The command messages queued behind the one being handled (up to MAX_DRAIN)."""
        out = []
        try:
            with self.cmd_sub.handle:
                for _ in range(self.MAX_DRAIN):
                    got = self.cmd_sub.handle.take_message(String, False)
                    if got is None:
                        break
                    out.append(got[0])
        except Exception as e:  # noqa: BLE001 - the queue is read again by the executor
            self.guard.reject('topic mission/command', f'could not drain the queue: {e}')
        return out

    def _on_command(self, msg):
        """One request object or a JSON array of them; one reply message (object or array) per message.

        Every message queued at this moment is taken at once, and ``stop``/``hold`` jump the queue:
        they run first and supersede the work queued before them (protocol.queue_plan)."""
        msgs = [msg] + self._drain_commands()
        batches = [protocol.parse_batch(m.data, allowed=protocol.MISSION_COMMANDS) for m in msgs]
        flat = [(b, i) for b, reqs in enumerate(batches) for i in range(len(reqs))]
        order, superseded = protocol.queue_plan([batches[b][i] for b, i in flat])
        answers = {}
        for k in order + sorted(superseded):
            b, i = flat[k]
            req = batches[b][i]
            if isinstance(req, protocol.ProtocolError):
                answers[k] = protocol.reply_object(req.id, error=(req.code, req.message))
            elif k in superseded:
                answers[k] = protocol.reply_object(req.id, error=(
                    protocol.REFUSED, f'{req.command}: superseded by a stop/hold queued after it'))
            elif req.command == 'set_gait' and req.args['gait'] != self.sm.gait:
                self._set_gait(req)                 # answered when General Control has answered
            else:
                answers[k] = self._reply_object(req, self._run(req.command, req.args))
        per_message = [[] for _ in msgs]
        for k, (b, _i) in enumerate(flat):
            if k in answers:
                per_message[b].append(answers[k])
        for m, replies in zip(msgs, per_message):
            if replies:
                self._publish_replies(replies, batch=m.data.lstrip().startswith('['))

    def _publish_replies(self, replies, batch):
        data = protocol.sanitize(replies if batch else replies[0])
        self.pub_reply.publish(String(data=json.dumps(data, separators=(',', ':'), allow_nan=False)))

    @staticmethod
    def _reply_object(req, outcome):
        if outcome.ok:
            return protocol.reply_object(req.id, outcome.as_dict())
        return protocol.reply_object(req.id, error=(protocol.REFUSED, outcome.message))

    def _reply(self, req, outcome):
        self._publish_replies([self._reply_object(req, outcome)], batch=False)

    def _set_gait(self, req):
        self.set_gait(req.args, lambda outcome: self._reply(req, outcome))

    def set_gait(self, args: dict, reply):
        """A gait change is General Control's 'gait' parameter: set it, then answer ``reply(Outcome)``.

        The answer comes within gait_timeout_s: General Control's parameter service can be
        discovered before its node spins (a slow start), and the caller must not wait forever. A
        late success still updates the gait Mission Control reports (General Control's is the truth).
        """
        refusal = self.sm.precheck_set_gait(**args)
        if refusal is None and not self.gait_client.service_is_ready():
            refusal = 'general_control is not available to change the gait'
        if refusal is not None:
            reply(Outcome(False, self.sm.state, refusal))
            return
        gait, speed = args['gait'], args.get('speed')
        param = Parameter(name='gait', value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=gait))
        future = self.gait_client.call_async(SetParameters.Request(parameters=[param]))
        pending = {'answered': False, 'timer': None}

        def finish(outcome):
            if pending['timer'] is not None:
                self.destroy_timer(pending['timer'])
                pending['timer'] = None
            if not pending['answered']:
                pending['answered'] = True
                reply(outcome)

        def timed_out():
            finish(Outcome(False, self.sm.state, f'general_control did not answer within {self.gait_timeout_s:g} s '
                           '(it may still switch the gait when it does)'))

        def done(f):
            try:
                result = f.result().results[0]
                ok, why = bool(result.successful), result.reason
            except Exception as e:  # noqa: BLE001 - any failure refuses the command
                ok, why = False, str(e)
            if ok:
                before = self.sm.gait
                self.sm.gait_applied(gait, speed)
                self.get_logger().info(f'gait {before} -> {gait} (general_control accepted)')
                self._publish_status()
                finish(Outcome(True, self.sm.state, f'gait {gait} at {self.sm.speed:g} m/s'))
            else:
                finish(Outcome(False, self.sm.state, f'general_control refused the gait: {why}'))
        pending['timer'] = self.create_timer(self.gait_timeout_s, timed_out)
        future.add_done_callback(done)

    def _srv_command(self, name, response):
        outcome = self._run(name, protocol.validate_args(name, {}))
        response.success, response.message = outcome.ok, f'{outcome.state}: {outcome.message}'
        return response

    def _srv_status(self, request, response):
        response.success = True
        response.message = json.dumps(protocol.sanitize(self.status_dict()), allow_nan=False)
        return response

    def _run(self, name, args):
        if name == 'inspect' and not self.sample_client.service_is_ready():
            return Outcome(False, self.sm.state, 'environmental_inspection is not available (inspection/sample_now)')
        before = self.sm.state
        outcome = self.sm.command(name, args, seconds(self))
        # (rclpy forbids one call site logging at two severities: separate calls)
        if not outcome.ok:
            self.get_logger().warning(f'{name} {args}: refused: {outcome.message}')
        elif self.sm.state != before:
            self.get_logger().info(f'{name} {args}: accepted: {outcome.message}')
        self._changed(before)
        return outcome

    def _after(self, fn):
        before = self.sm.state
        fn(seconds(self))
        self._changed(before)

    def _changed(self, before):
        self._apply_height_restart()
        if self.sm.state != before:
            self.get_logger().info(f'state {before} -> {self.sm.state}: {self.sm.reason}')
            self._send_velocity()
            self._publish_status()
            self._write_checkpoint()
            if self.sm.state == FAULT:
                self._publish_diagnostics()
        if hasattr(self, 'actions'):
            self.actions.update()          # goals that ended with this change

    # ---- periodic --------------------------------------------------------------------------
    def _on_tick(self):
        if self.get_clock().now().nanoseconds == 0:
            return              # use_sim_time before the first /clock: time has not started
        if self._resume is not None:
            self._apply_resume(seconds(self))
        self._apply_height_restart()
        self._after(lambda now: self.sm.tick(now, self.odometry.height_m))
        self.actions.tick(seconds(self))
        if self.sm.inspection_requested:
            self.sm.inspection_requested = False
            self._start_inspection()
        if self.sm.transition_requested or self.sm.transition_stop:
            self._request_transition()
        self._send_velocity()
        h = PointStamped()
        h.header.stamp = self.get_clock().now().to_msg()
        h.header.frame_id = 'tree'
        # NaN while the estimate is invalid (after a fall): the documented invalid marker
        h.point.z = float(self.odometry.height_m) if self.sm.height_valid else math.nan
        self.pub_height.publish(h)

    def _request_transition(self):
        """mount / dismount: General Control's ``mount`` or ``dismount`` service (true starts its sequence,
        false stops it); the end comes back as its ``general_control: mount`` status on /diagnostics."""
        kind, start = self.sm.transition_requested, not self.sm.transition_stop
        self.sm.transition_requested, self.sm.transition_stop = None, False
        if kind is None:
            kind = 'dismount' if self.sm.state == 'dismounting' else 'mount'
        client = self.dismount_client if kind == 'dismount' else self.mount_client
        if not client.service_is_ready():
            if not start:
                return
            # General Control's service may not be discovered yet (a graph just started): ask again each
            # tick, and give up with the reason after service_wait_s
            now = seconds(self)
            first = self._transition_asked.setdefault(kind, now)
            if now - first < self.service_wait_s:
                self.sm.transition_requested = kind
                return
            self._transition_asked.pop(kind, None)
            self._after(lambda t: self.sm.on_transition(
                kind, False, f'general_control/{kind} not available after {self.service_wait_s:g} s', t))
            return
        self._transition_asked.pop(kind, None)

        def done(f):
            try:
                r = f.result()
            except Exception as exc:  # noqa: BLE001 (the service's failure is reported, not raised)
                r = None
                why = str(exc)
            if start and (r is None or not r.success):
                why = r.message if r is not None else why
                self._after(lambda t: self.sm.on_transition(kind, False, f'general_control refused: {why}', t))
        client.call_async(SetBool.Request(data=start)).add_done_callback(done)

    def _send_velocity(self):
        t = Twist()
        t.linear.x = float(self.sm.velocity())
        self.pub_cmd.publish(t)

    def _start_inspection(self):
        if not self.sample_client.service_is_ready():
            self._after(lambda now: self.sm.inspection_done(False, 'environmental_inspection not available', now))
            return
        future = self.sample_client.call_async(TakeSample.Request())

        def done(f):
            try:
                res = f.result()
                ok, message = bool(res.success), res.message
                # the answer carries the sample (the Inspect action's result)
                self.requested_sample = dict(sample_dict(res.sample), mission_state='inspecting') if ok else None
            except Exception as e:  # noqa: BLE001 - any failure of the call ends the inspection
                ok, message = False, str(e)
                self.requested_sample = None
            self._after(lambda now: self.sm.inspection_done(ok, 'sample taken' if ok else message, now))
        future.add_done_callback(done)

    def status_dict(self) -> dict:
        s = self.sm.snapshot()
        support = self.odometry.claw_support_max_rad
        legs = status_msg.legs_object(self.joints, lambda _claw, angle: angle <= support)
        s.update(stamp=seconds(self), joints=self.joints, legs=legs, odometry=self.odometry.snapshot(),
                 last_inspection=self.last_inspection, inspections=self.inspections,
                 fall_detection=self._fall_snapshot())
        return s

    def _publish_status(self):
        self.pub_status.publish(status_msg.to_msg(self.status_dict(), self.actions.claws(),
                                                  self.get_clock().now().to_msg()))

    def _publish_diagnostics(self):
        if self._time_started():
            self._write_checkpoint()          # once a second: the height estimate moves between changes
        writers = self.count_publishers('battery')
        if writers > 1:          # a source check: the robot has one battery monitor
            self.guard.reject('topic battery', f'{writers} publishers (expected 1)')
        sm = self.sm
        level = 2 if sm.state == FAULT else 1 if (sm.battery == 'low' or (
            sm.state == HOLDING and sm.reason.startswith('general_control'))) else 0
        values = {'state': sm.state, 'height_m': f'{sm.height:.4f}', 'target_height_m': sm.target_height,
                  'battery_voltage': sm.battery_voltage, 'battery': sm.battery, 'velocity_mps': sm.velocity(),
                  'faults': '; '.join(sm.faults.values()) or 'none', 'height_valid': sm.height_valid}
        self.pub_diag.publish(array(self, [status('mission_control: mission', level, f'{sm.state}: {sm.reason}',
                                                  values), self._fall_diagnostics()]))


    # ---- fall detection (fall_detect.py): imu + the claw angles of joint_states ------------------
    def _setup_fall_detection(self):
        p = lambda *a, **k: declare(self, *a, **k)
        self.fall_enabled = p('fall_detection', True, 'detect falls from imu and the claw angles in joint_states')
        self.imu_timeout_s = p('imu_timeout_s', 1.0, 'no imu reading this long: fall detection blind (WARN) [s]',
                               0.01, 600.0)
        defaults = FallParams()
        values = {name: p(f'fall.{name}', getattr(defaults, name), doc, lo, hi)
                  for name, (doc, lo, hi) in FALL_PARAM_DOC.items()}
        try:
            self.fall = FallDetector(FallParams(**values))
        except ValueError as e:
            raise StartError(f'fall detection parameters: {e}') from None
        self._imu_last = None           # node time of the last imu reading
        self._fall_started = seconds(self)
        # sensor QoS (best effort, so any IMU driver connects) with a deep queue: a busy executor must not
        # lose readings, since a window missing some makes no verdict (fall_detect.py)
        imu_qos = sensor_data(200)
        self.create_subscription(Imu, 'imu', self._on_imu, imu_qos)

    @staticmethod
    def _stamp(msg, fallback: float) -> float:
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        return t if t > 0.0 else fallback

    def _fall_claws(self, msg):
        if not self.fall_enabled:
            return
        index = {n: i for i, n in enumerate(msg.name)}
        try:
            claws = [msg.position[index[c]] for c in CLAWS]
        except (KeyError, IndexError):
            return
        self.fall.update_claws(self._stamp(msg, seconds(self)), claws)

    def _on_imu(self, msg):
        la, av, q = msg.linear_acceleration, msg.angular_velocity, msg.orientation
        values = (la.x, la.y, la.z, av.x, av.y, av.z, q.x, q.y, q.z, q.w)
        if not all(math.isfinite(v) and abs(v) < 1e6 for v in values):
            self.guard.reject('topic imu', 'a reading not finite or beyond any sensor range')
            return
        now = seconds(self)
        self._imu_last = now
        a = (la.x, la.y, la.z)
        self._gravity = a if self._gravity is None else tuple(g + 0.05 * (x - g) for g, x in zip(self._gravity, a))
        if not self.fall_enabled or self.fall.fallen:
            return
        # REP 145: orientation_covariance[0] == -1 means no orientation estimate
        orientation = None if msg.orientation_covariance[0] == -1.0 else (q.x, q.y, q.z, q.w)
        verdict = self.fall.update_imu(self._stamp(msg, now), (la.x, la.y, la.z), (av.x, av.y, av.z), orientation)
        if verdict is not None:
            self.get_logger().error(f'{verdict.reason} (height estimate {self.odometry.height_m:.3f} m now invalid)')
            self._after(lambda t: self.sm.on_fall(verdict.reason, t, verdict.as_dict()))

    def _tilt_deg(self):
        """The body normal's angle from the vertical [deg], from the low-passed imu acceleration (at rest:
        gravity's reaction), or None without readings."""
        return None if self._gravity is None else tilt_deg(self._gravity)

    def _apply_height_restart(self):
        """A reset with a height restarts the estimate there, and the fall detector afresh."""
        if self.sm.height_restart is not None:
            h, self.sm.height_restart = self.sm.height_restart, None
            self.odometry.restart(h)
            self.fall.reset()
            self.get_logger().info(f'height estimate restarted at {h:g} m')

    def _fall_snapshot(self) -> dict:
        s = self.fall.snapshot()
        s.update(enabled=self.fall_enabled,
                 imu_age_s=None if self._imu_last is None else round(seconds(self) - self._imu_last, 3))
        return s

    def _fall_diagnostics(self):
        now = seconds(self)
        since = self._imu_last if self._imu_last is not None else self._fall_started
        values = {k: v for k, v in self.fall.snapshot().items() if k != 'verdict'}
        if not self.fall_enabled:
            level, message = 0, 'off (fall_detection false)'
        elif self.fall.fallen:
            level, message = 2, self.fall.verdict.reason
        elif now - since > max(self.imu_timeout_s, self.sm.config.startup_grace_s if self._imu_last is None
                               else 0.0):
            level, message = 1, f'no imu reading for {now - since:.1f} s: falls cannot be detected'
        else:
            level, message = 0, 'no fall'
        return status('mission_control: fall detection', level, message, values)


def main(args=None):
    return run_node(MissionControl, args, 'mission_control', executor='single')
