<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_bringup</name>
  <version>0.1.0</version>
  <description>
    Bring-up of the Kamanbare climbing robot's node graph: the graph description (config/graph.yaml
    and its parser), the launch file, the composed mode and the Foxglove bridge.
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- node main, parameters, diagnostics, QoS, stamps -->
  <exec_depend>kamanbare_common</exec_depend>
  <!-- the recorder of the graph, and the schemas and QoS of the Foxglove bridge -->
  <exec_depend>kamanbare_bag</exec_depend>
  <exec_depend>kamanbare_description</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the composed mode: the node classes of the graph -->
  <exec_depend>kamanbare_sim</exec_depend>
  <exec_depend>kamanbare_actuators</exec_depend>
  <exec_depend>kamanbare_general_control</exec_depend>
  <exec_depend>kamanbare_mission</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>kamanbare_testing</test_depend>
  <!-- test_composed also runs kamanbare_evaluation's runner in composed mode, which cannot be a
       dependency here (kamanbare_evaluation depends on this package) -->
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>python3-websockets</test_depend>
  <test_depend>nav_msgs</test_depend>
  <test_depend>sensor_msgs</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>geometry_msgs</test_depend>
  <test_depend>tf2_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
