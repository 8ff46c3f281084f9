# A mission as data (walk.yaml explains the keys), here a template the graph description expands
# (kamanbare_bringup graph.py, climb_inspect_descend): climb in stages of inspect_every_m to
# target_m, inspecting at each stage and at the top, then descend to the start.
description: climb to a target height, inspect at intervals, descend
uses: [height, inspect_every, speed]
mission:
  template: climb_inspect_descend
  target_m: '{height}'
  inspect_every_m: '{inspect_every}'
  speed: '{speed}'
  timeout_per_m: 150.0    # sim seconds allowed per metre of climbing (descent: descend_timeout_per_m, 1000)
