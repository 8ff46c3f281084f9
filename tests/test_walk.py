"""The first closed loop: sim, actuators_control and general_control as separate processes walk.

The sim runs flat ground in lockstep through the chain (sim frame -> general_control -> actuators_control
-> sim) as fast as it can; the test commands a forward walk on cmd_vel and judges from ground truth
(ground_truth/odom) and from joint_states.

Documented bounds (README, "The robot walks"): in 20 s of sim time at 0.1 m/s commanded the body
moves forward at least 0.8 m, drifts sideways less than 0.25 m, never tilts more than 0.35 rad,
and the hip angles keep the walk's phase lags (LEG4 0.25, LEG2 0.5, LEG3 0.75 behind LEG1,
within 0.06 cycle).
"""

import math

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from kamanbare_bringup import graph as gr
from kamanbare_description.names import HIPS
from kamanbare_general_control.analysis import analyse
from kamanbare_general_control.network import GAITS

NS = '/kamanbare'
SIM_SECONDS = 20.0


def start_graph(launch, tmp_path, scenario='walk'):
    """The control chain of the graph description's scenario (sim, actuators_control, general_control
    in lockstep, as fast as the machine can), standing until the test's one cmd_vel."""
    plan = gr.resolve(gr.load_graph(), scenario, {'record': False, 'real_time_factor': 0.0}, run_dir=tmp_path)
    assert plan.namespace == NS
    # one command for the whole test (no supervisor)
    change = {'general_control': {'stand_until_cmd_vel': True, 'cmd_vel_timeout': 0.0}}
    return [launch(cmd, name=name) for name, cmd in plan.commands(('sim', 'actuators_control', 'general_control'),
                                                                   change)]


def yaw_roll_pitch(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return yaw, roll, pitch


def test_the_robot_walks_forward(launch, ros, tmp_path):
    procs = start_graph(launch, tmp_path)
    odom, joints, refs = [], [], []
    ros.node.create_subscription(Odometry, f'{NS}/ground_truth/odom', odom.append, qos_profile_sensor_data)
    ros.node.create_subscription(JointState, f'{NS}/joint_states', joints.append, qos_profile_sensor_data)
    ros.node.create_subscription(JointState, f'{NS}/joint_references', refs.append, qos_profile_sensor_data)
    cmd = ros.node.create_publisher(Twist, f'{NS}/cmd_vel', 10)
    ros.spin_until(lambda: refs and odom and cmd.get_subscription_count() > 0, 60, 'the graph to come up')
    forward = Twist()
    forward.linear.x = 0.1
    cmd.publish(forward)
    stamp = lambda m: m.header.stamp.sec + m.header.stamp.nanosec * 1e-9  # noqa: E731
    t_start = stamp(odom[-1])
    ros.spin_until(lambda: stamp(odom[-1]) - t_start > SIM_SECONDS, 240, f'{SIM_SECONDS:g} s of sim time')
    for p in procs:
        assert p.proc.poll() is None, f'{p.name} died'

    run = [m for m in odom if stamp(m) >= t_start]
    p0, p1 = run[0].pose.pose.position, run[-1].pose.pose.position
    yaw0 = yaw_roll_pitch(run[0].pose.pose.orientation)[0]
    dx, dy = p1.x - p0.x, p1.y - p0.y
    along = dx * math.cos(yaw0) + dy * math.sin(yaw0)
    across = -dx * math.sin(yaw0) + dy * math.cos(yaw0)
    tilt = max(max(abs(r), abs(p)) for _, r, p in (yaw_roll_pitch(m.pose.pose.orientation) for m in run))
    print(f'walked {along:.3f} m forward, {across:+.3f} m sideways, max tilt {tilt:.3f} rad '
          f'in {stamp(run[-1]) - stamp(run[0]):.1f} s of sim time')
    assert along >= 0.8
    assert abs(across) < 0.25
    assert tilt < 0.35

    js = [m for m in joints if stamp(m) >= t_start + 5.0]
    idx = [list(js[0].name).index(h) for h in HIPS]
    t = np.array([stamp(m) for m in js])
    hips = np.array([[m.position[i] for i in idx] for m in js])
    result = analyse(t, hips - hips.mean(axis=0))
    print('hip phase lags', [round(x, 3) for x in result.phase_lags], 'period', round(result.period, 3))
    for got, want in zip(result.phase_lags, GAITS['walk']):
        assert abs((got - want + 0.5) % 1.0 - 0.5) < 0.06, result.phase_lags
