<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_description</name>
  <version>0.1.0</version>
  <description>
    Robot description of the Kamanbare climbing robot: the URDF and its generator, the names of
    legs, joints, claws, links and frames, leg geometry and joint limits, the forward and inverse
    kinematics, and the state publisher (robot_description, /tf, /tf_static).
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- node main, parameters, diagnostics, QoS, stamps -->
  <exec_depend>kamanbare_common</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pybullet-pip</test_depend>
  <test_depend>kamanbare_testing</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
