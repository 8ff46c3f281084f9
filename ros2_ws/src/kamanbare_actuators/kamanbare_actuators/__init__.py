"""Actuators Control of the Kamanbare robot: ``boards`` (ROS-free motor-board logic),
``urdf_limits`` (joint limits from the URDF) and ``actuators_node`` (the ROS 2 node)."""
