"""Test helpers: a stand-in for the rest of the robot, published from the test process.

Not a test module (no ``test_`` prefix); the node tests load it by path.
"""

from __future__ import annotations

import json
import random
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import BatteryState, Illuminance, Imu, JointState, RelativeHumidity, Temperature
from std_msgs.msg import String

from kamanbare_interfaces.msg import CpgState

CHANNELS = tuple(n for k in (1, 2, 3, 4) for n in (f'j{k}1', f'j{k}2', f'j{k}3', f'claw{k}'))
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class FakeRobot:
    """Actuators + General Control + sim IMU stand-in: joint_states whose gait follows cmd_vel, cpg/output,
    battery, imu, and General Control's heartbeat on /diagnostics (10 Hz).

    Each leg sweeps its hip from +A to -A with its claw closed (stance) while cmd_vel.linear.x > 0
    (the reverse for < 0), then opens its claw for two messages and jumps back (swing). With the
    legs a quarter sweep apart, three or four grip at any time; the body's advance per message is
    about v*dt, which is what Mission Control's gait odometry must recover. The IMU reads 1 g upwards
    (the body level, standing or walking steadily) with the sim's noise; ``falling`` True makes it read
    free fall (0 g).
    """

    def __init__(self, node, rate=50.0, reach=0.14, amp=0.3):
        self.node, self.dt, self.reach, self.amp = node, 1.0 / rate, reach, amp
        self.pub_js = node.create_publisher(JointState, 'joint_states', 10)
        self.pub_cpg = node.create_publisher(CpgState, 'cpg/output', 10)
        self.pub_batt = node.create_publisher(BatteryState, 'battery', 10)
        self.pub_diag = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.pub_imu = node.create_publisher(Imu, 'imu', 10)
        self.falling = False
        self.rnd = random.Random(7)
        node.create_subscription(Twist, 'cmd_vel', self._on_cmd, 50)
        self.cmd: list = []               # (monotonic ns, linear.x)
        self.v = 0.0
        self.theta = [amp - k * amp / 2 for k in range(4)]
        self.swing = [0, 0, 0, 0]
        self.alive = True
        self.voltage = 12.4
        self.timer = node.create_timer(self.dt, self._tick)
        self.battery_timer = node.create_timer(0.2, self._battery)
        self.heartbeat_timer = node.create_timer(0.1, self._heartbeat)

    def _on_cmd(self, msg):
        self.v = msg.linear.x
        self.cmd.append((self.node.get_clock().now().nanoseconds, msg.linear.x))

    def _tick(self):
        if not self.alive:
            return
        claws = []
        for k in range(4):
            if self.swing[k] > 0:
                self.swing[k] -= 1
                self.theta[k] = self.amp if self.v >= 0 else -self.amp
                claws.append(0.8)
                continue
            self.theta[k] -= self.v * self.dt / self.reach
            if abs(self.theta[k]) > self.amp:
                self.swing[k] = 2
            claws.append(0.0)
        pos = {}
        for k in range(4):
            pos[f'j{k + 1}1'] = self.theta[k]
            pos[f'j{k + 1}2'] = 0.0
            pos[f'j{k + 1}3'] = 0.0
            pos[f'claw{k + 1}'] = claws[k]
        js = JointState()
        js.header.stamp = self.node.get_clock().now().to_msg()
        js.name = list(CHANNELS)
        js.position = [float(pos[n]) for n in CHANNELS]
        self.pub_js.publish(js)
        cpg = CpgState(gait='walk', running=True, leg=['LEG1', 'LEG2', 'LEG3', 'LEG4'],
                       output=[float(t) for t in self.theta])
        cpg.header.stamp = js.header.stamp
        self.pub_cpg.publish(cpg)
        imu = Imu()
        imu.header.stamp = js.header.stamp
        imu.header.frame_id = 'imu_link'
        imu.orientation.w = 1.0
        n = self.rnd.gauss
        imu.linear_acceleration.x, imu.linear_acceleration.y = n(0, 0.02), n(0, 0.02)
        imu.linear_acceleration.z = (0.0 if self.falling else 9.81) + n(0, 0.02)
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = n(0, 0.002), n(0, 0.002), 0.0
        self.pub_imu.publish(imu)

    def _heartbeat(self):
        if self.alive:
            self.report(0, 'CPG running, walk', name='general_control: cpg')

    def _battery(self):
        if self.alive:
            b = BatteryState()
            b.voltage = float(self.voltage)
            b.percentage = float('nan')
            self.pub_batt.publish(b)

    def report(self, level: int, message: str, name='general_control: claws'):
        a = DiagnosticArray()
        s = DiagnosticStatus(name=name, message=message, hardware_id='kamanbare')
        s.level = bytes([level])
        a.status = [s]
        self.pub_diag.publish(a)

    def speeds_since(self, t_ns):
        return [v for t, v in self.cmd if t >= t_ns]


class Sensors:
    """Raw environment sensors at 20 Hz with noise; switches to make them faulty."""

    def __init__(self, node):
        self.rnd = random.Random(3)
        self.pubs = {'t': node.create_publisher(Temperature, 'env/temperature', 10),
                     'h': node.create_publisher(RelativeHumidity, 'env/humidity', 10),
                     'l': node.create_publisher(Illuminance, 'env/illuminance', 10)}
        self.temperature = 21.0
        self.humidity_stuck = False
        self.illuminance_on = True
        node.create_timer(0.05, self._tick)

    def _tick(self):
        n = self.rnd.gauss
        self.pubs['t'].publish(Temperature(temperature=self.temperature + n(0, 0.05), variance=0.0025))
        self.pubs['h'].publish(RelativeHumidity(relative_humidity=0.6 if self.humidity_stuck else 0.6 + n(0, 0.01)))
        if self.illuminance_on:
            self.pubs['l'].publish(Illuminance(illuminance=12000.0 + n(0, 50)))


class JsonTopic:
    """Collects a std_msgs/String JSON topic."""

    def __init__(self, node, topic, qos=50):
        self.items: list = []
        node.create_subscription(String, topic, lambda m: self.items.append(json.loads(m.data)), qos)

    @property
    def last(self):
        return self.items[-1] if self.items else None


class SampleTopic:
    """Collects typed inspection samples (kamanbare_interfaces/InspectionSample) as the protocol's records."""

    def __init__(self, node, topic='inspection/sample', qos=50):
        from kamanbare_interfaces.msg import InspectionSample
        from kamanbare_mission.mission_bridge import sample_dict
        self.items: list = []
        node.create_subscription(InspectionSample, topic, lambda m: self.items.append(sample_dict(m)), qos)

    @property
    def last(self):
        return self.items[-1] if self.items else None


class StatusTopic:
    """Collects Mission Control's typed mission/status as the protocol's telemetry dicts."""

    def __init__(self, node, topic='mission/status', qos=None):
        from kamanbare_interfaces.msg import MissionStatus
        from kamanbare_mission.status_msg import to_dict
        self.items: list = []
        node.create_subscription(MissionStatus, topic, lambda m: self.items.append(to_dict(m)), qos or LATCHED)

    @property
    def last(self):
        return self.items[-1] if self.items else None


class Spinner:
    """Spins the harness executor in a thread while the test does blocking I/O."""

    def __init__(self, ros):
        self.ros, self._stop = ros, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            self.ros.executor.spin_once(timeout_sec=0.02)

    def __enter__(self):
        self._interval = sys.getswitchinterval()
        sys.setswitchinterval(0.0005)       # the test's main thread must not starve the spin thread
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self.thread.join(5)
        sys.setswitchinterval(self._interval)
