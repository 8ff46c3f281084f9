# A mission as data: Mission Control commands (PROTOCOL.md) with what each step waits for. Read by
# the graph description of kamanbare_bringup (a scenario's `mission: walk`) and run by the mission
# driver of kamanbare_evaluation, in the graph and offline. Placeholders {name} take the scenario's
# values (config/graph.yaml of kamanbare_bringup, `values`).
#
# Step keys: command, args, until (Mission Control's state to wait for), inspections (that many
# more inspection samples), timeout (sim seconds), target_tolerance (the height estimate that close
# to args.height, else the step is sent again), retries, always (runs even after a failed step).
description: walk forward on flat ground (gait odometry counts the distance as 'height'), sample, stop
uses: [speed, distance]
mission:
  - {command: set_gait, args: {gait: walk, speed: '{speed}'}}
  - {command: climb_to, args: {height: '{distance}'}, until: holding, timeout: 30.0, target_tolerance: 0.05}
  - {command: inspect, until: holding, inspections: 1, timeout: 10.0}
  - {command: stop, until: idle, timeout: 5.0, always: true}
