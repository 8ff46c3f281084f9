# The four claws at one instant.

std_msgs/Header header
ClawState[] claws
