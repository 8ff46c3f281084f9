# End switches of the joints (and claws) at one instant.

int8 OPEN=0           # neither end switch closed
int8 LOWER=-1         # the lower end switch is closed
int8 UPPER=1          # the upper end switch is closed

std_msgs/Header header
string[] name         # channel names: j11 j12 j13 claw1 ... j41 j42 j43 claw4
int8[] state          # per name: OPEN, LOWER or UPPER
