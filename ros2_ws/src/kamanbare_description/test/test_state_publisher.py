"""The state_publisher node as a process: the latched URDF, /tf_static, /tf from joint_states with
odom -> base_link and the ground-truth frame, bad input, a bad URDF."""

import math
import signal
import subprocess

from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from kamanbare_description import urdf_text
from kamanbare_description.names import BASE_LINK, CHANNELS, GROUND_TRUTH_FRAME, IMU_LINK, LINKS, ODOM_FRAME
from kamanbare_testing import child_env, executable

NS = '/kamanbare'
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)


def test_state_publisher_publishes_the_description_and_every_link(launch, ros):
    node = launch(executable('kamanbare_description', 'state_publisher') + [
        '--ros-args', '-r', f'__ns:={NS}', '-p', 'publish_rate:=0.0'], name='state_publisher')
    desc, static, tf = [], [], []
    ros.node.create_subscription(String, f'{NS}/robot_description', desc.append, LATCHED)
    ros.node.create_subscription(TFMessage, '/tf_static', static.append, LATCHED)
    ros.node.create_subscription(TFMessage, '/tf', tf.append, 100)
    pub = ros.node.create_publisher(JointState, f'{NS}/joint_states', 10)
    imu = ros.node.create_publisher(Imu, f'{NS}/imu', 10)
    truth = ros.node.create_publisher(Odometry, f'{NS}/ground_truth/odom', 10)
    ros.spin_until(lambda: desc and static and pub.get_subscription_count() > 0, 60, 'the latched topics')
    assert desc[0].data == urdf_text()
    fixed = [(t.header.frame_id, t.child_frame_id, t.transform.translation.z) for t in static[-1].transforms]
    assert fixed == [(BASE_LINK, IMU_LINK, 0.01)]

    def joints(k, j11):
        m = JointState(name=list(CHANNELS), position=[0.0] * len(CHANNELS))
        m.position[0] = j11
        m.header.stamp.sec = k
        return m
    o = Imu()
    o.orientation.w = 1.0
    imu.publish(o)
    gt = Odometry()
    gt.pose.pose.position.z, gt.pose.pose.orientation.w = 0.5, 1.0
    truth.publish(gt)
    k = [0]

    def tick():
        k[0] += 1
        pub.publish(joints(k[0], 0.1 * math.sin(k[0] * 0.3)))
    ros.node.create_timer(0.05, tick)
    ros.spin_until(lambda: any(GROUND_TRUTH_FRAME in {t.child_frame_id for t in m.transforms} for m in tf)
                   and len(tf) >= 5, 30, '/tf with the ground-truth frame')
    last = {t.child_frame_id: t for t in tf[-1].transforms}
    assert set(last) == (set(LINKS) - {IMU_LINK}) | {GROUND_TRUTH_FRAME}      # base_link (from odom) and 16 links
    assert last[BASE_LINK].header.frame_id == ODOM_FRAME and last[GROUND_TRUTH_FRAME].header.frame_id == ODOM_FRAME
    assert last['coxa1_1'].header.frame_id == BASE_LINK and last['claw_4'].header.frame_id == 'canela_4'
    # coxa1_1 turns with j11 about the body normal (-z on a left leg), stamped as the joint_states
    yaws = {}
    for m in tf:
        for t in m.transforms:
            if t.child_frame_id == 'coxa1_1':
                r = t.transform.rotation
                yaws[t.header.stamp.sec] = 2 * math.atan2(r.z, r.w)
    for sec, yaw in yaws.items():
        assert abs(yaw - (math.pi / 2 - 0.1 * math.sin(sec * 0.3))) < 1e-5, (sec, yaw)
    assert len(set(round(v, 6) for v in yaws.values())) > 2

    # bad input: non-finite entries, a JointState too long, mismatched lengths; the node goes on
    bad = joints(1000, float('nan'))
    pub.publish(bad)
    pub.publish(JointState(name=[f'x{i}' for i in range(100)], position=[0.0] * 100))
    pub.publish(JointState(name=['j11', 'j12'], position=[0.0]))
    n = len(tf)
    ros.spin_until(lambda: len(tf) > n + 3, 30, '/tf after bad input')
    assert node.proc.poll() is None
    assert 'input rejected' in node.output()
    # Ctrl-C in a terminal under ros2 launch: SIGINT from the terminal and again from launch
    node.proc.send_signal(signal.SIGINT)
    node.proc.send_signal(signal.SIGINT)
    assert node.proc.wait(30) == 0, node.output()[-2000:]


def test_a_missing_urdf_ends_the_start_with_one_line(tmp_path):
    proc = subprocess.run(executable('kamanbare_description', 'state_publisher') + [
        '--ros-args', '-p', f'urdf_path:={tmp_path}/none.urdf'], capture_output=True, text=True, timeout=60,
        env=child_env())
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == f'state_publisher: error: URDF not found: {tmp_path}/none.urdf'
    bad = tmp_path / 'bad.urdf'
    bad.write_text('<robot><link name="a"/><link name="b"/></robot>')
    proc = subprocess.run(executable('kamanbare_description', 'state_publisher') + [
        '--ros-args', '-p', f'urdf_path:={bad}'], capture_output=True, text=True, timeout=60, env=child_env())
    assert proc.returncode == 2 and 'do not form one tree' in proc.stderr
