"""The sim node as a real process: lockstep /clock, PWM drive, timeouts, bad PWM, claw switch, topics."""

import math
import signal
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Illuminance, Imu, JointState, RelativeHumidity, Temperature
from std_msgs.msg import String

from kamanbare_description.names import CHANNELS
from kamanbare_general_control.sensor_frame import FrameMsg
from kamanbare_interfaces.msg import ClawState, ClawStates
from kamanbare_testing import child_env, executable

NS = '/kamanbare'
WARN = b'\x01'


def sim_cmd(*params, rtf=0.0):
    cmd = executable('kamanbare_sim', 'sim') + ['--ros-args', '-r', f'__ns:={NS}', '-p', f'real_time_factor:={rtf}']
    for p in params:
        cmd += ['-p', p]
    return cmd


class Probe:
    """Subscribes to the sim's outputs and, while ``duty`` is set, answers every tick."""

    def __init__(self, ros):
        self.ros = ros
        n = ros.node
        self.pub = n.create_publisher(JointState, f'{NS}/motor_commands', 10)
        self.pots = self.switches = None
        self.clock = None
        self.clocks = 0
        self.answered = 0
        self.frames = 0               # frames received
        self.answered_frame = 0       # the count of frames at the last answer
        self.diags = []
        self.duty = None
        self.override = None          # a raw JointState to send instead of the duty (bad input)
        n.create_subscription(FrameMsg, f'{NS}/hardware/frame', self._on_pots, 10)
        n.create_subscription(Clock, '/clock', self._on_clock, 10)
        n.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.diags.extend(m.status), 10)

    def _on_clock(self, m):
        self.clock = m.clock.sec + m.clock.nanosec * 1e-9
        self.clocks += 1

    def _on_pots(self, m):
        """The tick's sensor frame: position = potentiometers, switches = end switches."""
        self.pots = self.switches = m
        self.frames += 1
        if self.override is not None:
            msg = self.override
            msg.header.stamp = m.header.stamp
            self.pub.publish(msg)
            self.override = None
        elif self.duty is not None:
            c = JointState()
            c.header.stamp = m.header.stamp
            c.name = list(CHANNELS)
            c.effort = [float(self.duty.get(n, 0.0)) for n in CHANNELS]
            self.pub.publish(c)
            self.answered += 1
            self.answered_frame = self.frames

    def settled(self):
        """The tick after the last answer has arrived (its frame and its /clock): lockstep now waits."""
        if self.frames <= self.answered_frame or self.pots is None:
            return False
        return self.clock == self.pots.header.stamp.sec + self.pots.header.stamp.nanosec * 1e-9

    def pot(self, name):
        return self.pots.position[list(self.pots.name).index(name)]

    def switch(self, name):
        return self.switches.switches[list(self.switches.name).index(name)]

    def drive(self, ticks, timeout=30.0, **duty):
        self.duty = duty
        start = self.answered
        self.ros.spin_until(lambda: self.answered - start >= ticks, timeout, f'{ticks} answered ticks')
        self.duty = None

    def diag(self, part, level=None, text=None):
        for s in self.diags:
            if s.name.endswith(part) and (level is None or s.level == level) and (text is None or text in s.message):
                return s
        return None


def test_lockstep_drives_the_joint_and_reports_a_timeout(launch, ros):
    sim = launch(sim_cmd('lockstep_timeout:=3.0', 'diagnostics_period:=0.5'), name='sim')
    p = Probe(ros)
    ros.spin_until(lambda: p.pots is not None, 30.0, 'first potentiometer reading')
    p.drive(5)                                               # lockstep engaged
    frames, pots = {}, {}
    key = lambda m: m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec  # noqa: E731
    matched = set()

    def on_matched(topic):
        return SubscriptionEventCallbacks(matched=lambda info: info.current_count > 0 and matched.add(topic))
    ros.node.create_subscription(FrameMsg, f'{NS}/hardware/frame', lambda m: frames.setdefault(key(m), m), 100,
                                 event_callbacks=on_matched('frame'))
    ros.node.create_subscription(JointState, f'{NS}/hardware/potentiometers', lambda m: pots.setdefault(key(m), m),
                                 100, event_callbacks=on_matched('potentiometers'))
    ros.spin_until(lambda: matched == {'frame', 'potentiometers'}, 10.0, f'the new subscriptions matched ({matched})')
    q0, t0, c0 = p.pot('j21'), p.clock, p.clocks
    wall = time.monotonic()
    p.drive(120, j21=0.5)
    ros.spin_until(lambda: p.pot('j21') > q0 + 0.2, 5.0, 'j21 moving forward')
    # every tick answered at once: 120 ticks in far less than one timeout per tick
    assert time.monotonic() - wall < 20.0
    assert p.clock - t0 >= 119 * 0.005 - 1e-9
    assert p.clocks - c0 >= 119
    # one frame per tick; the separate potentiometer topic at sensor_topics_rate (20 Hz: every 10th
    # tick), the same readings as that tick's frame
    # this test's own frame listener may take the last frames a moment after the probe has answered them
    ros.spin_until(lambda: sum(1 for k in frames if k > int(t0 * 1e9)) >= 119, 10.0, 'the driven ticks\' frames')
    ticks = sorted(k for k in frames if k > int(t0 * 1e9))
    assert len(ticks) >= 119 and all(b - a == 5_000_000 for a, b in zip(ticks, ticks[1:]))
    shared = [k for k in ticks if k in pots]
    assert 10 <= len(shared) <= 14 and all(k % 50_000_000 == 0 for k in shared), [k * 1e-9 for k in shared]
    assert all(list(pots[k].position) == list(frames[k].position) for k in shared)
    f0 = frames[ticks[0]]
    assert len(f0.switches) == 16 and f0.tick == round(ticks[0] / 5_000_000) and f0.control_period == 0.005
    assert f0.imu.header.stamp == f0.header.stamp and f0.battery.voltage > 0
    q1 = p.pot('j21')
    p.drive(120, j21=-0.5)
    ros.spin_until(lambda: p.pot('j21') < q1 - 0.2, 5.0, 'j21 moving back')
    # no command: the clock stays put until the timeout ...
    ros.spin_until(p.settled, 5.0, 'the unanswered tick (its frame and /clock)')
    frozen, n = p.clock, p.clocks
    ros.spin_for(1.2)                                        # a while without a command: no tick may come
    assert p.clock == frozen and p.clocks == n, 'lockstep: no command, no tick'
    # ... then the sim advances and says so
    ros.spin_until(lambda: p.clock > frozen, 5.0, 'the tick after the timeout')
    ros.spin_until(lambda: p.diag('lockstep', WARN, 'timeout'), 5.0, 'lockstep timeout on /diagnostics')
    assert 'lockstep timeout' in sim.output()
    assert sim.proc.poll() is None


def test_bad_pwm_is_rejected_and_reported_and_claw_trips_its_switch(launch, ros):
    # use_sim_time: true (as a graph file may give every node) must not make the clock master wait for itself
    sim = launch(sim_cmd('lockstep_timeout:=0.3', 'diagnostics_period:=0.5', 'use_sim_time:=true'), name='sim')
    p = Probe(ros)
    ros.spin_until(lambda: p.pots is not None and p.switches is not None, 30.0, 'first sensor readings')
    # no controller yet: t = 0 is held (no timeout although lockstep_timeout is 0.3 s), its frame offered again
    frames = []
    ros.node.create_subscription(JointState, f'{NS}/hardware/potentiometers', frames.append, 10)
    ros.spin_for(1.6)                        # a while longer than lockstep_timeout: no timeout may come
    assert p.clock == 0.0 and len(frames) >= 2, (p.clock, len(frames))
    assert all(f.header.stamp.sec == 0 and f.header.stamp.nanosec == 0 for f in frames)
    assert not p.diag('lockstep', WARN)
    p.drive(3)
    assert p.clock > 0.0
    good = list(CHANNELS)
    bad = {
        'outside [-1, 1]': (good, [1.5] + [0.0] * 15),
        'nan': (good, [math.nan] + [0.0] * 15),
        'unknown channel': (good[:-1] + ['j99'], [0.0] * 16),
        'length mismatch': (good, [0.0] * 15),
    }
    q0 = p.pot('j11')
    for reason, (names, efforts) in bad.items():
        m = JointState()
        m.name = names
        m.effort = efforts
        p.override = m
        ros.spin_until(lambda: p.override is None, 10.0, 'sending the bad command')
        ros.spin_until(lambda r=reason: p.diag('motor_commands', WARN, r), 10.0, f'diagnostics for "{reason}"')
    assert abs(p.pot('j11') - q0) < 0.02, 'a rejected command is never applied'
    assert sim.proc.poll() is None, 'the sim survives bad input'
    # the claw: open, then close on nothing -> fully closed, lower micro switch closed
    p.drive(20, claw1=1.0)
    ros.spin_until(lambda: p.switch('claw1') == 0.0 and p.pot('claw1') > 0.3, 5.0, 'claw1 open')
    p.drive(60, claw1=-1.0)
    ros.spin_until(lambda: p.switch('claw1') == -1.0, 5.0, 'claw1 switch tripped')
    assert abs(p.pot('claw1')) < 0.02
    sim.proc.send_signal(signal.SIGTERM)
    assert sim.proc.wait(15) == 0, 'SIGTERM ends the sim cleanly'


def test_all_topics_paced_to_the_wall_clock_and_clean_exit(launch, ros):
    sim = launch(sim_cmd('lockstep:=false', 'env_rate:=20.0', 'battery_rate:=20.0', 'world:=tree',
                         'tree_radius:=0.3', 'battery_charge:=0.05', 'diagnostics_period:=0.5', rtf=1.0), name='sim')
    n = ros.node
    got = {}
    clock = []
    n.create_subscription(Clock, '/clock',
                          lambda m: clock.append((time.monotonic(), m.clock.sec + m.clock.nanosec * 1e-9)), 10)
    types = {'battery': BatteryState, 'imu': Imu, 'ground_truth/odom': Odometry, 'env/temperature': Temperature,
             'env/humidity': RelativeHumidity, 'env/illuminance': Illuminance, 'ground_truth/claws': ClawStates}
    for topic, t in types.items():
        n.create_subscription(t, f'{NS}/{topic}', lambda m, k=topic: got.setdefault(k, m), 10)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    n.create_subscription(String, f'{NS}/robot_description', lambda m: got.setdefault('desc', m), latched)
    ros.spin_until(lambda: len(got) == len(types) + 1, 30.0, f'every topic (have {sorted(got)})')
    assert '<robot name="kamanbare">' in got['desc'].data
    b = got['battery']
    assert 9.6 < b.voltage < 10.5 and 0.04 < b.percentage < 0.0501 and b.current < 0, 'a low battery shows'
    diags = []
    n.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.extend(m.status), 10)
    ros.spin_until(lambda: any(d.name.endswith('battery') and d.level == WARN and d.message == 'low' for d in diags),
                   10.0, 'battery low on /diagnostics')
    assert got['imu'].header.frame_id == 'imu_link'
    assert abs(got['imu'].linear_acceleration.x) > 5.0, 'head up on the trunk: gravity along the body x axis'
    assert got['ground_truth/odom'].pose.pose.position.z > 0.3
    assert 15.0 < got['env/temperature'].temperature < 35.0
    assert 0.0 <= got['env/humidity'].relative_humidity <= 1.0
    assert got['env/illuminance'].illuminance > 0.0
    claws = got['ground_truth/claws'].claws
    assert [c.grip for c in claws] == [ClawState.GRIPPING] * 4, 'the claws start gripping the trunk'
    assert [c.name for c in claws] == ['claw1', 'claw2', 'claw3', 'claw4'] and all(c.closed for c in claws)
    # real_time_factor 1: sim time never runs ahead of the wall clock (a loaded machine may make
    # it lag, so only the upper bound is a pacing check; with real_time_factor 0 it runs 2-5x)
    start = len(clock)
    ros.spin_until(lambda: len(clock) > start and clock[-1][0] - clock[start][0] > 2.0, 10.0, '2 s of /clock')
    (w0, t0), (w1, t1) = clock[start], clock[-1]
    assert 0.0 < (t1 - t0) / (w1 - w0) < 1.1, f'{t1 - t0:.3f} sim s in {w1 - w0:.3f} wall s'
    assert sim.stop() == 0, 'SIGINT ends the sim cleanly'


def test_start_on_the_ground_and_grip_limits_reach_the_sim(launch, ros):
    sim = launch(sim_cmd('lockstep:=false', 'world:=wall', 'start_on_ground:=true', 'start_distance:=0.2',
                         'claw_shear_force:=50.0', 'claw_pull_force:=30.0', 'battery_rate:=20.0'), name='sim')
    got = {}
    ros.node.create_subscription(ClawStates, f'{NS}/ground_truth/claws', lambda m: got.setdefault('claws', m), 10)
    ros.node.create_subscription(Odometry, f'{NS}/ground_truth/odom', lambda m: got.setdefault('odom', m), 10)
    ros.spin_until(lambda: len(got) == 2, 30.0, 'claw states and odometry')
    assert [c.grip for c in got['claws'].claws] == [ClawState.FREE] * 4, 'on the ground: no claw grips'
    # no controller holds the legs here (they fold): only where the robot stands is checked
    pose = got['odom'].pose.pose.position
    assert abs(pose.x - (0.2 + 0.14)) < 0.01 and abs(pose.y) < 0.01, 'on the ground 0.2 m in front of the wall'
    # a pace that means a frozen sim is refused with the reason; 0 (free running) and 0.5 are taken
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    client = ros.node.create_client(SetParameters, f'{NS}/sim/set_parameters')

    def set_rtf(x):
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=x)
        return ros.call(client, SetParameters.Request(parameters=[Parameter(name='real_time_factor', value=value)]))
    (r,) = set_rtf(5e-324).results
    assert not r.successful and 'real_time_factor' in r.reason and 'at least' in r.reason
    assert set_rtf(0.5).results[0].successful and set_rtf(0.0).results[0].successful
    assert sim.stop() == 0


def test_bad_start_parameters_stop_with_a_clear_message(tmp_path):
    cases = ((['world:=moon'], "parameter world: 'moon' is not one of flat, slope, wall, tree"),
             ([f'urdf_path:={tmp_path}/none.urdf'], 'URDF not found'),
             (['physics_dt:=0.5'], 'parameter physics_dt: 0.5 is out of range [0.0001, 0.01]'),
             (['gui:=true'], 'X display'),
             (['world:=slope', 'slope_angle:=-10.0', 'start_on_ground:=true'], 'rise'),
             (['real_time_factor:=0.001'], 'parameter real_time_factor: 0.001: 0 (free running) or at least'))
    for params, text in cases:
        cmd = executable('kamanbare_sim', 'sim') + ['--ros-args', '-r', f'__ns:={NS}']
        for x in params:
            cmd += ['-p', x]
        r = subprocess.run(cmd, capture_output=True, text=True, env=child_env(DISPLAY=''), timeout=60)
        # exit 2 and one line naming the cause, never a traceback
        assert r.returncode == 2, (params, r.returncode, r.stderr[-2000:])
        last = r.stderr.strip().splitlines()[-1]
        assert last.startswith('sim: error: ') and text in last, (params, r.stderr[-2000:])
        assert 'Traceback' not in r.stderr, r.stderr[-2000:]
