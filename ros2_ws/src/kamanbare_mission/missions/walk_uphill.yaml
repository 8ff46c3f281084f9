# A mission as data (walk.yaml explains the keys): walk up a slope to a height, sample, stop.
description: walk up a slope to a height (gait odometry), sample, stop
uses: [speed, height]
mission:
  - {command: set_gait, args: {gait: walk, speed: '{speed}'}}
  - {command: climb_to, args: {height: '{height}'}, until: holding, timeout: 50.0, target_tolerance: 0.05,
     retries: 2}
  - {command: inspect, until: holding, inspections: 1, timeout: 10.0}
  - {command: stop, until: idle, timeout: 5.0, always: true}
