# Everything the hardware (or the simulator) measures in one control tick, in one message.
# Controllers in lockstep answer tick k's frame before tick k+1 exists.

std_msgs/Header header            # stamp = the tick's time t_k (sim time in the simulator)
uint64 tick                       # control tick index k (0 at start)
float64 control_period            # control period [s]: t_k = k * control_period from the start

string[] name                     # the channels: j11 j12 j13 claw1 ... j41 j42 j43 claw4
float64[] position                # potentiometer reading per channel [rad]
float64[] velocity                # joint velocity per channel [rad/s]; empty when not measured
float64[] effort                  # joint effort per channel (motor current [A] on the boards); empty when not measured
int8[] switches                   # end switch per channel: SwitchStates OPEN, LOWER, UPPER

ClawState[] claws                 # the four claws
sensor_msgs/Imu imu               # body IMU (frame imu_link)
sensor_msgs/BatteryState battery  # body battery
