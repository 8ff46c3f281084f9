<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_general_control</name>
  <version>0.1.0</version>
  <description>
    General Control of the Kamanbare climbing robot: the Matsuoka CPG library (ROS-free), the
    kamanbare-cpg command line tool and the general_control node that turns the CPG into joint
    references.
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- node main, parameters, diagnostics, QoS, stamps -->
  <exec_depend>kamanbare_common</exec_depend>
  <exec_depend>kamanbare_interfaces</exec_depend>
  <exec_depend>kamanbare_description</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>kamanbare_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>kamanbare_testing</test_depend>
  <test_depend>kamanbare_bag</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>rosgraph_msgs</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>diagnostic_msgs</test_depend>
  <test_depend>geometry_msgs</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
