# general_control parameters for climbing, found by:
#   kamanbare-tune climb --budget 31 --check-seeds 1 2 --out ros2_ws/src/kamanbare_tuning/config/climb-tuned.yaml --journal runs/climb-journal.jsonl --no-progress
# evaluated by offline runs of 8 s at a 0.05 m/s command on wall, trunk, seeds 0:
#   mean speed along the surface +0.0196 m/s (defaults +0.0156), falls 0, fewest gripping claws 3
#   on seeds 1, 2 (not used by the search): -0.0010 m/s (defaults +0.0155), feasible: NO
# Use: ros2 run kamanbare_general_control general_control --ros-args --params-file <this file>
#      scripts/sweep --params <this file> ...; kamanbare-tune climb --params <this file> (start from it)
/**:
  ros__parameters:
    stride: 0.07642
    foot_duty_factor: 0.81933
    min_period: 0.97204
    settle_time: 0.02
    reach_speed: 0.04267
    foot_lift: 0.03052
