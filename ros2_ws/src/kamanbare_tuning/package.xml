<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kamanbare_tuning</name>
  <version>0.1.0</version>
  <description>
    Tuning and sweeps for the Kamanbare climbing robot (ROS-free): kamanbare-tune cpg finds Matsuoka
    CPG parameters for a wanted period, amplitude, gait and transient with CMA-ES on a vectorised
    batch integrator; kamanbare-sweep runs scenarios x values x seeds as offline runs in local
    processes or on a Ray cluster; kamanbare-tune climb optimises gait and climbing parameters for
    climbing speed under safety constraints through the same execution layer.
  </description>
  <maintainer email="kamanbare@example.org">Kamanbare developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>kamanbare_general_control</exec_depend>
  <exec_depend>kamanbare_evaluation</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- CMA-ES (pip package cma) and the optional Ray cluster layer (pip package ray) come from
       requirements.txt; the rosdep database has no key for them. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
