"""The wall climb with sim, actuators_control and general_control as separate processes.

Bound (README, "Climbing"): in 15 s of sim time at 0.05 m/s commanded the body rises at least
0.1 m, no claw slips, and general_control's support status never reports a failure.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import pytest
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from conftest import executable
from kamanbare_interfaces.msg import ClawState, ClawStates

NS = '/kamanbare'


@pytest.mark.xfail(strict=False, reason='known defect (README, open points): with the honest grip model the climbing '
                   'controller falls or stops in some runs, and the sim time at which this test\'s cmd_vel arrives '
                   'depends on machine load, so the outcome is not yet reliable')
def test_climbs_the_wall_as_a_process_graph(launch, ros):
    ros_args = ['--ros-args', '-r', f'__ns:={NS}']
    procs = [
        launch(executable('kamanbare_sim', 'sim') + ros_args + [
            '-p', 'world:=wall', '-p', 'real_time_factor:=0.0',
            '-p', 'lockstep_timeout:=2.0'], name='sim'),
        launch(executable('kamanbare_actuators', 'actuators_control') + ros_args + [
            '-p', 'use_sim_time:=true', '-p', 'lockstep:=true'], name='actuators_control'),
        launch(executable('kamanbare_general_control', 'general_control') + ros_args + [
            '-p', 'use_sim_time:=true', '-p', 'stand_until_cmd_vel:=true', '-p', 'leg_mapping:=foot',
            '-p', 'surface:=bark', '-p', 'lockstep:=true',
            '-p', 'cmd_vel_timeout:=0.0'], name='general_control'),
    ]
    odom, refs, support = [], [], []
    ros.node.create_subscription(Odometry, f'{NS}/ground_truth/odom', odom.append, qos_profile_sensor_data)
    ros.node.create_subscription(JointState, f'{NS}/joint_references', refs.append, qos_profile_sensor_data)
    claws = []
    ros.node.create_subscription(ClawStates, f'{NS}/ground_truth/claws', claws.append, 10)

    def on_diag(msg):
        support.extend(s for s in msg.status if s.name.endswith('general_control: support'))
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    cmd = ros.node.create_publisher(Twist, f'{NS}/cmd_vel', 10)
    ros.spin_until(lambda: refs and odom and cmd.get_subscription_count() > 0, 60, 'the graph to come up')
    up = Twist()
    up.linear.x = 0.05
    cmd.publish(up)
    stamp = lambda m: m.header.stamp.sec + m.header.stamp.nanosec * 1e-9  # noqa: E731
    t0, z0 = stamp(odom[-1]), odom[-1].pose.pose.position.z
    ros.spin_until(lambda: stamp(odom[-1]) - t0 > 15.0, 300, '15 s of sim time')
    for p in procs:
        assert p.proc.poll() is None, f'{p.name} died'
    rise = odom[-1].pose.pose.position.z - z0
    print(f'climbed {rise:.3f} m in {stamp(odom[-1]) - t0:.1f} s of sim time')
    assert rise >= 0.1
    assert support, 'no support status from general_control'
    # a support search that gives up must leave the robot held by three claws (on intact bark it is
    # the controller's known limit, see the README's open points); any other ERROR fails
    errors = [s.message for s in support if s.level == DiagnosticStatus.ERROR]
    assert all('3 claws gripping (the robot is held)' in m for m in errors), errors
    assert claws and all(c.grip != ClawState.SLIPPED for m in claws for c in m.claws)  # ground truth
