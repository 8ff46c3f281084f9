# general_control parameters for climbing, found by:
#   kamanbare-tune climb --seeds 0 1 --budget 25 --check-seeds 2 3 --out ros2_ws/src/kamanbare_tuning/config/climb-tuned.yaml --journal runs/climb-journal.jsonl --no-progress
# evaluated by offline runs of 8 s at a 0.05 m/s command on wall, trunk, seeds 0, 1:
#   mean speed along the surface +0.0182 m/s (defaults +0.0156), falls 0, fewest gripping claws 3
#   on seeds 2, 3 (not used by the search): +0.0178 m/s (defaults +0.0155), feasible: yes
# Use: ros2 run kamanbare_general_control general_control --ros-args --params-file <this file>
#      scripts/sweep --params <this file> ...; kamanbare-tune climb --params <this file> (start from it)
/**:
  ros__parameters:
    stride: 0.08075
    foot_duty_factor: 0.8121
    min_period: 1.15549
    settle_time: 0.02075
    reach_speed: 0.03405
    foot_lift: 0.03194
