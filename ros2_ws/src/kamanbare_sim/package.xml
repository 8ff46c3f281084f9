<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_sim</name>
  <version>0.1.0</version>
  <description>
    PyBullet stand-in for the Kamanbare climbing robot's hardware: ROS-free DC motor, H-bridge,
    battery, potentiometer, micro-switch, claw, environment and world models, and the sim node
    (clock master, lockstep with the actuator commands).
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- node main, parameters, diagnostics, QoS, stamps -->
  <exec_depend>kamanbare_common</exec_depend>
  <exec_depend>kamanbare_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>kamanbare_description</exec_depend>
  <exec_depend>kamanbare_general_control</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- a test also drives the sim with kamanbare_actuators' motor boards, which cannot be a dependency
       here (kamanbare_actuators' tests depend on this package) -->
  <test_depend>kamanbare_testing</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
