<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_actuators</name>
  <version>0.1.0</version>
  <description>
    Actuators Control of the Kamanbare climbing robot: the four per-leg motor boards (PID position
    loops from joint references and potentiometers to PWM), with safety (enable, watchdog, switch
    gating, reference validation) and per-board diagnostics.
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- node main, parameters, diagnostics, QoS, stamps -->
  <exec_depend>kamanbare_common</exec_depend>
  <exec_depend>kamanbare_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>kamanbare_description</exec_depend>
  <exec_depend>kamanbare_general_control</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>kamanbare_sim</test_depend>
  <test_depend>kamanbare_testing</test_depend>
  <test_depend>kamanbare_bag</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>python3-numpy</test_depend>
  <!-- test_step_response also runs kamanbare_evaluation's offline loop, which cannot be a dependency
       here (kamanbare_evaluation depends on this package) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
