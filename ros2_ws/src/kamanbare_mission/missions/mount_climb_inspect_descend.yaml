# climb_inspect_descend.yaml, starting on the ground in front of the trunk or wall: mount it first,
# and step back onto the ground at the end.
description: mount from the ground, climb to a target height inspecting at intervals, descend, dismount
uses: [height, inspect_every, speed]
mission:
  template: climb_inspect_descend
  target_m: '{height}'
  inspect_every_m: '{inspect_every}'
  speed: '{speed}'
  timeout_per_m: 150.0
  mount: true
  dismount: true
