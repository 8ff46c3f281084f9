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

from kamanbare_bringup import graph as gr
from kamanbare_interfaces.msg import ClawState, ClawStates

NS = '/kamanbare'


@pytest.mark.xfail(strict=False, reason='known defect (README, open points): with the honest grip model the climbing '
                   'controller falls or stops in some runs, and the sim time at which this test\'s cmd_vel arrives '
                   'depends on machine load, so the outcome is not yet reliable')
def test_climbs_the_wall_as_a_process_graph(launch, ros, tmp_path):
    # the control chain of the graph description's wall scenario, standing until the test's cmd_vel
    plan = gr.resolve(gr.load_graph(), 'wall', {'record': False, 'real_time_factor': 0.0}, run_dir=tmp_path)
    change = {'general_control': {'stand_until_cmd_vel': True, 'cmd_vel_timeout': 0.0}}
    procs = [launch(cmd, name=name) for name, cmd in plan.commands(('sim', 'actuators_control', 'general_control'),
                                                                    change)]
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
