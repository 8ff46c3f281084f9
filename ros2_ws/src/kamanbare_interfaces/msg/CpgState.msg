# The central pattern generator (coupled Matsuoka oscillators, two per leg) at one instant.

std_msgs/Header header
string gait                # walk, trot, pace or bound
bool running               # false: stopped, holding its outputs
string[] leg               # LEG1 .. LEG4
float64[] output           # per leg: the leg's output H_k (flexor minus extensor oscillator)
float64[] output_rate      # per leg: dH_k/dt [1/s]
float64[] u                # membrane potentials u1..u8 (neuron 2k-1 flexor, 2k extensor of leg k)
float64[] v                # self-inhibition states v1..v8
