# The Kamanbaré node graph, described once. Read by the runner (scripts/run, kamanbare_evaluation.runner)
# and by launch/kamanbare.launch.py (ros2 launch kamanbare_bringup kamanbare.launch.py), both through
# kamanbare_bringup.graph. See kamanbare_bringup/graph.py for the meaning of every key.
#
# Placeholders in parameter values and arguments: {run} = the run folder, {bag} = the bag directory
# inside it, {ns} = the namespace, and {<argument>} for the scenario/launch arguments (world, ...).
# params_files are '<package>/<path inside the package's share directory>'.

namespace: /kamanbare
use_sim_time: true            # for every node unless it says otherwise; the sim publishes /clock

nodes:
  # the bag recorder starts first (it picks up every topic as it appears) and stops last
  - name: recorder
    package: kamanbare_bag
    executable: kamanbare-bag
    # --append: a restarted recorder continues the bag in a new file (the crashed file is reindexed up to
    # its last flush, every flush_interval = 1 s; the time from that flush to the restart is the gap)
    arguments: [record, --all, --output, '{bag}', --append, --node-name, kamanbare_bag_recorder]
    use_sim_time: false       # its discovery and flush timers must run even when the sim pauses
    role: recorder            # stopped last, with SIGINT, so the bag is closed properly
    when: record              # only when recording is on (runner default; launch argument record)
    restart: on-failure
    max_restarts: 3
    ready: {log: 'Recording to'}

  - name: sim
    package: kamanbare_sim
    executable: sim
    use_sim_time: false       # it is the clock: it publishes /clock from its own steps
    parameters:
      world: '{world}'
      gui: '{gui}'
      # lockstep through the chain: the sim's frame -> general_control's references -> actuators_control's
      # command -> the sim steps (docs/interfaces.md, "Lockstep and the message budget")
      lockstep: true
      lockstep_timeout: 2.0   # longer than the controllers' own waits, so theirs report first
      real_time_factor: '{real_time_factor}'
      sensor_topics_rate: 20.0  # hardware/potentiometers, hardware/switches for users; controllers read hardware/frame
      clock_rate: 100.0         # /clock for the sim-time nodes' timers; the controllers tick on frame stamps
      # imu stays at every tick (imu_rate default): Mission Control's fall detection averages it
      seed: '{seed}'
      tree_radius: '{tree_radius}'
      slope_angle: '{slope_angle}'
      slope_bark: '{slope_bark}'
      ground_friction: '{ground_friction}'
      missing_fraction: '{missing_fraction}'
      patch_seed: '{patch_seed}'
      start_height: '{start_height}'
      start_gripped: '{start_gripped}'
      start_on_ground: '{start_on_ground}'
      start_distance: '{start_distance}'
      claw_hold_force: '{claw_hold_force}'
      claw_shear_force: '{claw_shear_force}'
      claw_pull_force: '{claw_pull_force}'
    restart: never            # a restarted sim would start the world and the clock again
    required: true            # without it the run ends
    ready: {topic: /clock, type: rosgraph_msgs/msg/Clock}

  - name: actuators_control
    package: kamanbare_actuators
    executable: actuators_control
    params_files: [kamanbare_actuators/config/actuators_control.yaml]
    parameters:
      lockstep: true          # answer each frame with the references of its tick
      lockstep_timeout: 1.0
      reference_rate: 200.0   # general_control's control_rate
    restart: on-failure
    max_restarts: 3
    ready: {topic: joint_states, type: sensor_msgs/msg/JointState}

  - name: general_control
    package: kamanbare_general_control
    executable: general_control
    params_files: [kamanbare_general_control/config/general_control.yaml]
    parameters:
      stand_until_cmd_vel: true
      lockstep: true          # one control tick per sensor frame
      lockstep_timeout: 0.5
      output_rate: 50.0       # cpg/output (plots, users); joint_references every tick
      diagnostics_period: 0.25  # Mission Control hears general_control by its /diagnostics
    restart: on-failure
    max_restarts: 3
    ready: {topic: cpg/output, type: kamanbare_interfaces/msg/CpgState}

  # robot_description (latched), /tf_static and /tf: every link from joint_states, odom -> base_link
  # from the robot's own estimate, ground_truth/base_link in the sim (kamanbare_description README)
  - name: state_publisher
    package: kamanbare_description
    executable: state_publisher
    restart: on-failure
    max_restarts: 3
    ready: {log: 'state publisher ready'}

  - name: environmental_inspection
    package: kamanbare_mission
    executable: environmental_inspection
    restart: on-failure
    max_restarts: 3
    ready: {diagnostic: 'environmental_inspection'}

  - name: mission_control
    package: kamanbare_mission
    executable: mission_control
    parameters:
      yaw_rate_rps: '{yaw_rate}'
      checkpoint_file: '{run}/mission_control.json'   # a restarted Mission Control resumes from it
    restart: on-failure
    max_restarts: 3
    ready: {topic: mission/status, type: kamanbare_interfaces/msg/MissionStatus}

  - name: communication
    package: kamanbare_mission
    executable: communication
    parameters:
      port: '{comm_port}'
      port_file: '{run}/communication.port'
    restart: on-failure
    max_restarts: 3
    ready: {log: 'listening on'}

  # the browser base station: the page and its WebSocket; the token and the commands go through
  # communication's TCP link (kamanbare_mission README, "Web base station")
  - name: web_station
    package: kamanbare_mission
    executable: web_station
    parameters:
      port: '{web_port}'
      comm_port: 0            # read from communication's port file
      comm_port_file: '{run}/communication.port'
      port_file: '{run}/web_station.port'
    when: web
    restart: on-failure
    max_restarts: 3
    ready: {log: 'serving http'}

  # every topic over the Foxglove WebSocket protocol, read-only (kamanbare_bringup README, "Foxglove")
  - name: foxglove_bridge
    package: kamanbare_bringup
    executable: foxglove_bridge
    use_sim_time: false       # its discovery and drain timers run on the wall clock
    parameters:
      port: '{foxglove_port}'
      port_file: '{run}/foxglove.port'
    when: foxglove
    restart: on-failure
    max_restarts: 3
    ready: {log: 'Foxglove WebSocket server on'}

# Arguments every scenario can set and the command line / launch arguments override.
arguments:
  world: flat
  gui: false
  real_time_factor: 0.0       # 0: as fast as the machine can (lockstep); --real-time: 1.0
  comm_port: 0                # the base-station TCP port; 0 = any free port, written to {run}/communication.port
  record: true
  web: false                  # the browser base station (scripts/run --web)
  web_port: 0                 # its HTTP/WebSocket port; 0 = any free port, written to {run}/web_station.port
  foxglove: false             # the Foxglove bridge (scripts/run --foxglove)
  foxglove_port: 8765

argument_help:
  world: {help: 'sim world', choices: [flat, slope, wall, tree]}
  gui: 'PyBullet window (the runner then paces the sim to the wall clock)'
  real_time_factor: {help: 'sim pace: 0 = as fast as the machine can (lockstep), 1 = the wall clock', min: 0.0,
                     max: 1000.0}
  comm_port: {help: 'base-station TCP port; 0 = any free port (written to {run}/communication.port)', min: 0,
              max: 65535}
  record: 'record every topic into {run}/bag (the report needs it)'
  web: 'the browser base station (web_station): page and WebSocket on 127.0.0.1, the Communication token'
  web_port: {help: 'browser base station port; 0 = any free port (written to {run}/web_station.port)', min: 0,
             max: 65535}
  foxglove: 'the Foxglove WebSocket bridge (foxglove_bridge): every topic, read-only, on 127.0.0.1'
  foxglove_port: {help: 'Foxglove WebSocket port (Foxglove connects to ws://localhost:<port>)', min: 0, max: 65535}

# Scenario values: --set NAME=VALUE changes them (scripts/run --list shows them with the scenario's
# defaults); a scenario's own 'values' override these defaults. A null default is not passed: the
# node keeps its own default, and a value set for a parameter the node does not have is an error.
values:
  seed: {default: 0, min: 0, max: 2147483647, help: 'seed of every sim noise source'}
  tree_radius: {default: 0.25, min: 0.03, max: 5.0, help: 'tree world: trunk radius [m]'}
  slope_angle: {default: 0.0, min: -90.0, max: 90.0, help: 'slope world: angle [deg], uphill towards +x'}
  slope_bark: {default: false, help: 'slope world: covered in bark, so the claws can grip it'}
  ground_friction: {default: 0.8, min: 0.0, max: 3.0, help: 'lateral friction of the ground and a plain slope'}
  missing_fraction: {default: 0.0, min: 0.0, max: 1.0, help: 'bark: fraction of bark patches a claw cannot grip'}
  patch_seed: {default: 0, min: 0, max: 2147483647, help: 'bark: which bark patches are missing'}
  start_height: {default: 0.5, min: 0.2, max: 15.0, help: 'wall/tree: start height of the body [m]'}
  start_gripped: {default: true, help: 'wall/tree/bark slope: start with the claws gripping the bark'}
  start_on_ground: {default: null, type: bool, help: 'start on the ground in front of the trunk or wall'}
  start_distance: {default: null, type: float, min: 0.0, max: 5.0,
                   help: 'start on the ground: distance from the trunk or wall [m]'}
  claw_hold_force: {default: null, type: float, min: 0.0, max: 1000.0,
                    help: 'former single grip limit [N]: sets the shear limit and 2/3 of it as pull-off limit'}
  claw_shear_force: {default: null, type: float, min: 0.0, max: 1000.0,
                     help: 'most force a claw grip holds along the bark [N]'}
  claw_pull_force: {default: null, type: float, min: 0.0, max: 1000.0,
                    help: 'most force a claw grip holds pulled off the bark [N]'}
  speed: {default: 0.05, min: 0.001, max: 0.2, help: "climbing/walking speed sent on cmd_vel [m/s] (Mission Control's max_speed_mps)"}
  yaw_rate: {default: null, type: float, min: -1.0, max: 1.0,
             help: 'yaw rate while moving, cmd_vel angular.z [rad/s] (Mission Control parameter yaw_rate_rps)'}
  height: {default: 0.3, min: 0.01, max: 30.0, help: 'climb target: height above the start [m] (gait odometry)'}
  inspect_every: {default: 0.1, min: 0.0, max: 30.0, help: 'inspect every this much height on the way up [m] (0 = only at the top)'}
  distance: {default: 1.0, min: 0.01, max: 30.0, help: 'walk: distance to walk [m] (gait odometry)'}

# Scenarios: arguments, per-node parameter overrides and the mission. A mission is named by its
# file beside Mission Control (kamanbare_mission/missions/<name>.yaml, installed in its share and
# found through the ament index) or given inline, as steps or a template. Mission steps are
# Mission Control commands (kamanbare_mission PROTOCOL.md); 'until' waits
# for Mission Control's state (and optionally for more inspection samples) within 'timeout' sim
# seconds; 'target_tolerance' also needs the height estimate that close to args.height (else the
# step is sent again, 'retries' times); 'always: true' steps run even after a failed step (the
# safe ending).
scenarios:
  walk:
    description: walk forward on flat ground (gait odometry counts the distance as 'height'), sample, stop
    duration: 40.0            # sim seconds at most
    arguments: {world: flat}
    mission: walk             # kamanbare_mission/missions/walk.yaml
    values: {distance: 1.0, speed: 0.1}

  trunk:
    description: climb the trunk to a target height, inspect at intervals, descend
    duration: 300.0
    arguments: {world: tree}
    nodes:
      # on bark: foot-path mapping and sensor-gated claws (README, Climbing); the trunk's radius
      # makes angular.z go around the trunk and shapes the posture to it
      general_control: {leg_mapping: foot, surface: bark, surface_radius: '{tree_radius}', reach_depth: 0.025}
    mission: climb_inspect_descend   # kamanbare_mission/missions/climb_inspect_descend.yaml
    values: {height: 0.3, inspect_every: 0.1}

  wall:
    description: the default mission - climb the vertical bark wall to a target height, inspect at intervals, descend
    duration: 300.0
    arguments: {world: wall}
    nodes:
      # on bark: foot-path mapping and sensor-gated claws (README, Climbing)
      general_control: {leg_mapping: foot, surface: bark}
    mission: climb_inspect_descend
    values: {height: 0.3, inspect_every: 0.1}

  mount_wall:
    description: start on the ground in front of the bark wall, mount it, climb in 0.1 m stages inspecting at each, descend, dismount
    duration: 400.0
    arguments: {world: wall}
    nodes:
      general_control: {leg_mapping: foot, surface: bark, start_on_ground: true}
      mission_control: {start_on_ground: true}
    mission: mount_climb_inspect_descend
    values: {height: 0.5, inspect_every: 0.1, start_on_ground: true, start_distance: 0.0}

  mount_trunk:
    description: start on the ground in front of the trunk, mount it, climb in 0.1 m stages inspecting at each, descend, dismount
    duration: 400.0
    arguments: {world: tree}
    nodes:
      general_control: {leg_mapping: foot, surface: bark, surface_radius: '{tree_radius}', reach_depth: 0.025,
                        start_on_ground: true}
      mission_control: {start_on_ground: true}
    mission: mount_climb_inspect_descend
    values: {height: 0.5, inspect_every: 0.1, start_on_ground: true, start_distance: 0.0}

  slope:
    description: walk up a 20 degree slope, sample, stop
    duration: 60.0
    arguments: {world: slope}
    nodes:
      general_control: {duty_factor: 0.75}
      mission_control: {surface_pitch_rad: 0.349}
    mission: walk_uphill
    values: {height: 0.15, slope_angle: 20.0, ground_friction: 1.2}

  slope45:
    description: climb a 45 degree slope covered in bark with the claws, inspect, descend
    duration: 300.0
    arguments: {world: slope}
    nodes:
      general_control: {leg_mapping: foot, surface: bark}
      mission_control: {surface_pitch_rad: 0.785}
    mission: climb_inspect_descend
    values: {height: 0.15, inspect_every: 0.05, slope_angle: 45.0, slope_bark: true}

  idle:
    description: start the graph and stand still (no mission) until --duration or Ctrl-C
    duration: 0.0             # 0 = until Ctrl-C
    arguments: {world: flat}
    mission: []

default_scenario: wall
