<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_evaluation</name>
  <version>0.1.0</version>
  <description>
    Runs of the Kamanbare node graph and their evaluation: the runner (process supervisor and
    mission driver, an action client of Mission Control), the offline in-process loop, the run
    metrics against ground truth, the report and figures, and the scenario matrix.
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>kamanbare_bringup</exec_depend>
  <exec_depend>kamanbare_bag</exec_depend>
  <!-- the mission client: Mission Control's actions and services -->
  <exec_depend>kamanbare_interfaces</exec_depend>
  <exec_depend>kamanbare_description</exec_depend>
  <exec_depend>kamanbare_sim</exec_depend>
  <exec_depend>kamanbare_actuators</exec_depend>
  <exec_depend>kamanbare_general_control</exec_depend>
  <exec_depend>kamanbare_mission</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>kamanbare_testing</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
