# One change of Mission Control's state.

float64 t                     # node time of the change [s] (sim time in the simulator)
string from_state             # a MissionStatus state constant
string to_state
string reason
