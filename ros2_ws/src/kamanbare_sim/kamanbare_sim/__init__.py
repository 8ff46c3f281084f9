"""PyBullet stand-in for the Kamanbare robot's hardware: ROS-free models plus the ``sim`` node."""
