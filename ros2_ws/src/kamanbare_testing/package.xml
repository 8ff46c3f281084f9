<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_testing</name>
  <version>0.1.0</version>
  <description>
    Test support shared by the Kamanbare packages' tests: the installed executable of a package,
    processes started and ended by PID (SIGINT, SIGTERM, SIGKILL with deadlines), one wait_for,
    and an rclpy probe node that spins until a condition holds.
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-pytest</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
