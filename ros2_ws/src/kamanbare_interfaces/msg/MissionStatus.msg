# Mission Control's general status (latched on mission/status).

string IDLE="idle"
string CLIMBING="climbing"
string HOLDING="holding"
string INSPECTING="inspecting"
string DESCENDING="descending"
string MOUNTING="mounting"
string DISMOUNTING="dismounting"
string FAULT="fault"

string BATTERY_UNKNOWN="unknown"
string BATTERY_OK="ok"
string BATTERY_LOW="low"
string BATTERY_CRITICAL="critical"

builtin_interfaces/Time stamp
string state                  # one of the state constants
string reason                 # why it is in that state
float64 target_height         # [m]; NaN without a target
float64 height                # estimated height [m]; NaN while invalid
bool height_valid             # false after a fall until a reset gives the height
string height_invalid_reason
float64 height_last_valid     # the estimate before it became invalid [m]
float64 velocity              # forward speed reference on cmd_vel [m/s]
string gait
float64 speed                 # climbing/descending speed [m/s]
bool on_surface               # on the bark (true) or on the ground in front of it (false)
string battery_status         # one of the BATTERY_ constants
float32 battery_voltage       # [V]; NaN unknown
float32 battery_fraction      # 0..1; NaN unknown
diagnostic_msgs/KeyValue[] faults   # cause -> message, while in fault
string[] silent               # monitored sources that went silent
ClawState[] claws             # from joint_states: claw angle and closed (grip UNKNOWN)
uint32 inspections            # inspection samples taken so far
string fall                   # the fall verdict's reason once a fall was detected ('' none)
string fall_cause             # free fall, tumbling or dropping ('' none)
float64 fall_time             # when the fall was detected [s]; NaN none
bool fall_detection           # the fall detector is on
bool fallen                   # the fall detector has seen a fall (until a reset)
string last_report            # General Control's last WARN/ERROR report ('' none)
uint8 last_report_level       # its diagnostic level: 1 WARN, 2 ERROR (0 none)
float64 last_report_time      # when it came [s]; NaN none
MissionTransition[] history   # the last state changes, oldest first
string[] monitored            # sources Mission Control listens for (general_control, actuators_control)
float64[] heard_age           # per monitored source: seconds since it was last heard; NaN never
string[] joint_names          # the joint angles last read from joint_states
float64[] joint_positions     # [rad], per joint_names
string odometry_method        # how the gait odometry estimates the height
float64 odometry_height       # the gait odometry's height [m]
float64 odometry_distance     # distance along the surface [m]
uint32[] odometry_strides     # strides per leg LEG1..LEG4
