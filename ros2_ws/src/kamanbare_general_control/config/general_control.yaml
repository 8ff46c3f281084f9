# General Control with the paper's tuned CPG (section 6.3): Tr 0.4, Ta 0.5, b 4, u0 1, a 1.8, c 1.2.
# Use:  ros2 run kamanbare_general_control general_control --ros-args -r __ns:=/kamanbare \
#         --params-file $(ros2 pkg prefix kamanbare_general_control)/share/kamanbare_general_control/config/general_control.yaml
/**:
  ros__parameters:
    tr: 0.4
    ta: 0.5
    b: 4.0
    u0: 1.0
    w_intra: -1.8
    w_inter: -1.2
    feed: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    gait: walk
    control_rate: 200.0
    integration_method: rk4
    integration_step: 0.001
    hip_gain: 1.0
    duty_factor: 0.85
    j2_stance: 0.0
    j2_lift: 0.35
    j3_stance: 0.0
    j3_lift: 0.25
    claw_open: 0.8
