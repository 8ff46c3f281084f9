<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_mission</name>
  <version>0.1.0</version>
  <description>
    Mission Control (state machine, status, safety), Communication (NDJSON TCP link to the base
    station) and Environmental Inspection (checked sensor samples tagged with the estimated
    height) of the Kamanbare climbing robot.
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- node main, parameters, diagnostics, QoS, stamps -->
  <exec_depend>kamanbare_common</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- the mission actions, the gait and command services, typed status -->
  <exec_depend>kamanbare_interfaces</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <!-- input_guard: the edge checks shared by every node of the graph -->
  <exec_depend>kamanbare_description</exec_depend>
  <exec_depend>kamanbare_general_control</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>python3-websockets</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- the fall detector's tests run the in-process closed loop (sim, motor boards, General Control);
       they also read kamanbare_evaluation's offline loop, which cannot be a dependency here
       (kamanbare_evaluation depends on this package) -->
  <test_depend>kamanbare_sim</test_depend>
  <test_depend>kamanbare_actuators</test_depend>
  <test_depend>kamanbare_testing</test_depend>
  <test_depend>python3-numpy</test_depend>
  <test_depend>rosgraph_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
