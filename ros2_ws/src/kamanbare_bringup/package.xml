<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_bringup</name>
  <version>0.1.0</version>
  <description>
    Bring-up tools of the Kamanbare climbing robot: kamanbare-bag, rosbag2-compatible MCAP bag
    recording, replay, info and reindex without rosbag2.
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- node main, parameters, diagnostics, QoS, stamps -->
  <exec_depend>kamanbare_common</exec_depend>
  <!-- the mission client: Mission Control's actions and services -->
  <exec_depend>kamanbare_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- zstd-compressed bags (kamanbare-bag record, compression zstd) need the pip package zstandard
       (requirements.txt); the rosdep database has no key for it. -->
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>kamanbare_sim</exec_depend>
  <exec_depend>kamanbare_actuators</exec_depend>
  <exec_depend>kamanbare_description</exec_depend>
  <exec_depend>kamanbare_general_control</exec_depend>
  <exec_depend>kamanbare_mission</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>sensor_msgs</test_depend>
  <test_depend>std_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
