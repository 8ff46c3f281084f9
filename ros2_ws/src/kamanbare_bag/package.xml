<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_bag</name>
  <version>0.1.0</version>
  <description>
    kamanbare-bag: rosbag2-compatible MCAP bag recording, replay, info and reindex without rosbag2,
    for any message type that is installed (robot-agnostic).
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- the node main (signals, clean stop, exit codes): a generic helper package, nothing robot-specific -->
  <exec_depend>kamanbare_common</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- zstd-compressed bags (kamanbare-bag record, compression zstd) need the pip package zstandard
       (requirements.txt); the rosdep database has no key for it. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-numpy</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>sensor_msgs</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>kamanbare_testing</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>tf2_msgs</test_depend>
  <test_depend>nav_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
