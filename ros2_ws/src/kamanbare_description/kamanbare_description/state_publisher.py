"""state_publisher node: ``robot_description``, ``/tf_static`` and ``/tf`` of Kamanbare.

What robot_state_publisher does, in Python (robot_state_publisher is C++ and not among the PyPI
wheels), plus the robot's ``odom -> base_link`` (REP 105):

* ``robot_description`` (std_msgs/String, transient local, depth 1): the URDF (``urdf_path``,
  empty: the installed kamanbare_description one), published once; late subscribers get it.
* ``/tf_static`` (tf2_msgs/TFMessage, transient local): every fixed joint of the URDF (imu_link).
* ``/tf``: every moving joint's child link in its parent link from ``joint_states`` (the URDF's
  kinematic tree, :class:`kamanbare_description.kinematics.RobotTree`), stamped with the message's
  stamp, at most ``publish_rate`` times per second of message time; ``odom -> base_link`` from the
  robot's own estimate (leg odometry with the IMU's attitude, :mod:`kamanbare_description.state`),
  in the same message; in the sim ``odom -> ground_truth/base_link`` from ``ground_truth/odom``.
  ``imu`` and ``ground_truth/odom`` are read at the /tf rate (their latest message), not per message.
* Frame names get ``frame_prefix`` (robot_state_publisher's parameter; for a second robot).
* Inputs are checked: a JointState with non-finite entries loses those entries, one longer than 64
  or with mismatched lengths is dropped; each rejection is counted and logged (rate limited).
"""

from __future__ import annotations

import sys
import time

from . import urdf_path
from .kinematics import LegGeometry, RobotTree, geometry_from_urdf
from .names import BASE_LINK, GROUND_TRUTH_FRAME, IMU_LINK, ODOM_FRAME
from .state import GroundTruthFrame, LegOdometry, OdometryParams, Throttle, joint_positions


def make_node_class():
    from geometry_msgs.msg import TransformStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    from kamanbare_common.params import declare
    from kamanbare_common.qos import LATCHED as latched
    from kamanbare_common.qos import SENSOR_DATA, latest

    def transform(stamp, parent, child, xyz, xyzw):
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id, t.child_frame_id = parent, child
        tr, r = t.transform.translation, t.transform.rotation
        tr.x, tr.y, tr.z = (float(v) for v in xyz)
        r.x, r.y, r.z, r.w = (float(v) for v in xyzw)
        return t

    class StatePublisher(Node):
        def __init__(self):
            super().__init__('state_publisher')

            def p(name, default, text, lo=None, hi=None):
                return declare(self, name, default, text, lo, hi)

            path = p('urdf_path', '', 'URDF file (empty: the installed kamanbare_description URDF)')
            self.prefix = p('frame_prefix', '', 'prefix of every frame name (as robot_state_publisher)')
            rate = p('publish_rate', 50.0, '/tf at most this often per second of joint_states time '
                     '(0 = every joint_states)', 0.0, 1000.0)
            odo = OdometryParams(
                claw_support_max_rad=p('claw_support_max_rad', 0.7, 'a leg supports while its claw is at or '
                                       'below this opening [rad] (leg odometry)', 0.0, 3.2),
                min_stance_legs=p('min_stance_legs', 2, 'legs that must support for the body to move', 1, 4),
                max_foot_step_m=p('max_foot_step_m', 0.05, 'a supporting foot moving farther between two '
                                  'joint_states is a glitch [m]', 0.001, 1.0),
                lift_margin_m=p('lift_margin_m', 0.005, 'a foot this much farther from the surface than the '
                                'lowest supporting one is in the swing [m] (0 = claws only)', 0.0, 1.0))
            self.publish_odom = p('publish_odom', True, 'publish odom -> base_link (the leg odometry)')
            truth = p('ground_truth_topic', 'ground_truth/odom', "the sim's true pose for "
                      "odom -> ground_truth/base_link ('' = none)")

            self.urdf_file = urdf_path(path)
            self.urdf = self.urdf_file.read_text()
            self.tree = RobotTree.from_urdf(self.urdf)
            try:
                geometry = geometry_from_urdf(self.urdf)
            except (KeyError, AttributeError, ValueError, TypeError):
                geometry = LegGeometry()
            imu_q = (0.0, 0.0, 0.0, 1.0)
            imu_joint = self.tree.by_child.get(IMU_LINK)
            if imu_joint is not None and imu_joint.parent == self.tree.root:
                imu_q = self.tree.joint_transform(imu_joint.name)[1]
            self.odometry = LegOdometry(geometry, odo, imu_q)
            self.truth = GroundTruthFrame()
            self.throttle = Throttle(1.0 / rate if rate > 0 else 0.0)
            self.rejected = 0
            self._last_warn = 0.0
            self.truth_tf = None

            self.pub_desc = self.create_publisher(String, 'robot_description', latched)
            self.pub_static = self.create_publisher(TFMessage, '/tf_static', latched)
            self.pub_tf = self.create_publisher(TFMessage, '/tf', 100)
            self.pub_desc.publish(String(data=self.urdf))
            stamp = self.get_clock().now().to_msg()
            self.pub_static.publish(TFMessage(transforms=[
                transform(stamp, self.f(j.parent), self.f(j.child), *self.tree.joint_transform(j.name))
                for j in self.tree.joints if j.type == 'fixed']))
            self.create_subscription(JointState, 'joint_states', self.on_joints, SENSOR_DATA)
            # imu (every tick) and the ground truth are read only when /tf goes out: their subscriptions
            # belong to a node that is never spun (no executor wake-up per message), keep only the
            # latest message, and are taken from in on_joints
            self.inputs = Node('state_publisher_inputs', namespace=self.get_namespace(), context=self.context)
            self.sub_imu = self.inputs.create_subscription(Imu, 'imu', lambda _m: None, latest())
            self.sub_truth = (self.inputs.create_subscription(Odometry, truth, lambda _m: None, latest())
                              if truth else None)
            self.get_logger().info(
                f'state publisher ready: URDF {self.urdf_file} ({len(self.tree.links)} links, '
                f'{len(self.tree.moving)} moving joints, {len(self.tree.fixed)} fixed), /tf at most '
                f'{rate:g}/s, odom -> {BASE_LINK} from leg odometry and the IMU'
                + (f', {GROUND_TRUTH_FRAME} from {truth}' if truth else ''))

        def f(self, frame: str) -> str:
            return self.prefix + frame

        def reject(self, what: str):
            self.rejected += 1
            now = time.monotonic()
            if now - self._last_warn >= 5.0 or self.rejected == 1:
                self._last_warn = now
                self.get_logger().warning(f'input rejected ({self.rejected} so far): {what}')

        def on_imu(self, msg):
            o = msg.orientation
            if not self.odometry.update_imu((o.x, o.y, o.z, o.w)):
                self.reject('imu orientation is not a rotation')

        def on_truth(self, msg):
            pp, o = msg.pose.pose.position, msg.pose.pose.orientation
            pose = self.truth.pose((pp.x, pp.y, pp.z), (o.x, o.y, o.z, o.w))
            if pose is None:
                self.reject(f'{GROUND_TRUTH_FRAME}: pose not finite')
                return
            self.truth_tf = transform(msg.header.stamp, self.f(ODOM_FRAME), self.f(GROUND_TRUTH_FRAME), *pose)

        @staticmethod
        def latest(sub):
            """The newest message queued on ``sub`` (a subscription of the unspun node), or None."""
            last = None
            with sub.handle:
                while True:
                    got = sub.handle.take_message(sub.msg_type, False)
                    if got is None:
                        return last
                    last = got[0]

        def on_joints(self, msg):
            positions, problem = joint_positions(msg.name, msg.position)
            if problem:
                self.reject(f'joint_states: {problem}')
            if not positions:
                return
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            due = self.throttle.due(t)
            if due:
                imu = self.latest(self.sub_imu)
                if imu is not None:
                    self.on_imu(imu)
                truth = self.latest(self.sub_truth) if self.sub_truth is not None else None
                if truth is not None:
                    self.on_truth(truth)
            self.odometry.update_joints(positions)
            if not due:
                return
            out = [transform(msg.header.stamp, self.f(parent), self.f(child), xyz, q)
                   for parent, child, xyz, q in self.tree.transforms(positions).values()]
            if self.publish_odom:
                out.append(transform(msg.header.stamp, self.f(ODOM_FRAME), self.f(BASE_LINK),
                                     self.odometry.position, self.odometry.orientation))
            if self.truth_tf is not None:
                out.append(self.truth_tf)
            self.pub_tf.publish(TFMessage(transforms=out))

        def destroy_node(self):
            self.inputs.destroy_node()
            super().destroy_node()

    return StatePublisher


def __getattr__(name):
    """``StatePublisher``: the node class (made on first use, so importing this module needs no ROS)."""
    if name == 'StatePublisher':
        cls = make_node_class()
        globals()['StatePublisher'] = cls
        return cls
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def main(args=None) -> int:
    """Run the node until SIGINT or SIGTERM; exit code 0, or 2 with one line on a bad start (no URDF,
    no tree, a bad parameter). The first signal stops it; later ones are ignored."""
    try:
        cls = make_node_class()
        from kamanbare_common.node import run_node
    except ImportError as e:
        print(f'state_publisher: error: {e} (build the workspace: scripts/setup)', file=sys.stderr)
        return 2
    return run_node(cls, args, 'state_publisher', executor='single')


if __name__ == '__main__':
    sys.exit(main())
