<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_common</name>
  <version>0.1.0</version>
  <description>
    What every node of the Kamanbare climbing robot shares: one node main (signals, clean shutdown,
    exit code 2 with one line on a bad parameter or configuration), ranged read-only parameter
    declaration with descriptors, REP 107 diagnostics builders, the QoS profiles (REP 2003) and
    sim-time stamp helpers.
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>kamanbare_testing</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
