# One environmental sample, tagged with the height it was taken at.

std_msgs/Header header
uint32 seq                          # 1, 2, ... per environmental_inspection process
string trigger                      # height, period or request
float64 height                      # estimated height [m]; NaN when the estimate was not valid
bool height_valid
string height_method                # how the height was estimated
float64 temperature                 # [degC]; NaN when the sensor failed its checks
float64 relative_humidity           # 0..1; NaN when failed
float64 illuminance                 # [lux]; NaN when failed
bool valid                          # every sensor passed its checks
diagnostic_msgs/KeyValue[] faults   # sensor -> why its value is missing
string mission_state                # Mission Control's state when the sample was taken ('' unknown)
