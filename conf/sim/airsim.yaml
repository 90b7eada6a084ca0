# @package _global_
# AirSim / Unreal scenes through the cosysairsim client (pip install 'dbfly[airsim]'); README
# "Real scenes (sim=airsim)". Built once per run into a pool of instances, one per episode flown at once.
sim:
  name: airsim
  factory: dbfly.sim.airsim.simulator_factory  # one pool of instances shared by the episodes flown at once
  protocol: dbfly  # dbfly: moveOnPath bounded in simulated time only | release: the released flight: duplicates dropped, a single point by moveToPosition (yaw 0), ends when the last point is passed; stuck (a sample < 0.1 m from the one 19 earlier) or 5 wall seconds = a collision
  # where the simulators are: running AirSim instances (host:port each) ...
  endpoints: [127.0.0.1:41451]
  # ... or the released scene server(s) that open them (replaces endpoints): [host:port, ...]
  scene_servers: []
  scene_ip: 127.0.0.1  # reopen_scenes' ip argument: the machine the scenes run on
  gpus: [0]  # GPU of each instance, cycled
  instances: null  # AirSim instances held; null: eval.batch_size
  instances_per_server: null  # null: spread evenly over scene_servers
  vehicle_name: ""
  front_camera: FrontCameraRecord
  down_camera: DownCameraRecord
  image_size: null  # [H, W] the cameras must deliver, e.g. [1024, 1024] as released; null: as delivered
  color_order: rgb  # arrays handed to the policy: rgb (= the saved training PNGs) | bgr (AirSim's bytes as sent, as the released loop passed them)
  velocity: 1.0  # m/s
  drivetrain: forward_only  # | max_degree_of_freedom
  lookahead: 1.0
  adaptive_lookahead: 0.0
  flight_time_factor: 3.0  # moveOnPath timeout_sec (simulated) = factor * path length / velocity + margin
  flight_time_margin_s: 10.0
  stuck_samples: 20  # protocol=release only: the window (deque(maxlen=20)); the newest sample against the oldest
  stuck_distance: 0.1  # m
  wall_timeout_s: 5.0  # protocol=release only: wall-clock seconds per flight (settings.json's ClockSpeed 10 makes it 50 simulated s)
  poll_period_s: 0.005  # wall seconds slept between state samples of a release flight (as released)
  spawn_target: true  # spawn the episode's target asset from its spawn-area record
  target_object_name: dbfly_target
  spawn_blueprint: false
  spawn_physics: false
  rpc_timeout_s: 20.0  # any single call, a whole path flight included
  reconnect_attempts: 2
  reconnect_wait_s: 0.5
  scene_open_timeout_s: 120.0
  scene_server_timeout_s: 300.0
eval:
  batch_size: 1  # one AirSim instance per episode flown at once (the released evaluation's batch); more: list them in sim.endpoints
