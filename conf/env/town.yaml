# TownBench through torchrl: hydra.utils.instantiate(cfg.env) gives a ready TransformedEnv.
# Every key of base_env.config is a key of TownEnv.default_config(); transforms run in order.
_target_: cirl_trl.envs.torchrl_env.make_env
base_env:
  _target_: cirl_trl.envs.torchrl_env.make_town_env
  num_envs: 1                       # towns stepped together in this process (batch size)
  config:
    town: town1                     # town1 (training) | town2 (new town)
    weather: ClearNoon              # any CARLA weather name, see cirl_trl.envs.WEATHERS
    task: navigation                # straight | one_turn | navigation | navigation_dynamic
    pose_index: null                # 0..24: a benchmark pose pair; null: random routes (training)
    terminate_on_collision: true    # the paper's training; CoRL2017 scoring sets false
    vehicles: null                  # null: the task's traffic
    pedestrians: null
    labels: false                   # true: also observe the camera's semantic labels (H x W uint8)
    camera:
      kind: top_down                # top_down | forward (set the crop to its size, e.g. 88 x 200)
      height_px: 80                 # top_down's size and scale
      width_px: 96
      m_per_px: 0.5                 # [m/px]: 30 m ahead, 10 m behind, 24 m across
      ego_row_fraction: 0.75
      forward:                      # kind: forward, a pinhole camera on the car (CARLA's)
        height_px: 88
        width_px: 200
        mount_height_m: 1.4         # [m] above the road, 2 m ahead of the car's centre
        pitch_down_deg: 15.0        # [deg] below the horizon (CARLA's pitch -15)
        fov_deg: 100.0              # [deg] horizontal field of view
        max_range_m: 80.0           # [m] nothing farther is drawn
transforms:
  image:                            # uint8 H x W x 3 -> float C x H x W in [0, 1]
    _target_: torchrl.envs.transforms.ToTensorImage
    in_keys: [image]
  crop:                             # keep what lies ahead, as CIL crops CARLA's frames
    _target_: cirl_trl.transforms.CropResize
    top: 0
    left: 0
    height: 64
    width: 96
    out_height: null                # resize after the crop (model=cil_paper: 88 x 200)
    out_width: null
  command_onehot:
    _target_: cirl_trl.transforms.CommandOneHot
  reward:                           # the paper's reward, from the measurements
    _target_: cirl_trl.transforms.CIRLReward
    scale: 1.0
    overlap_threshold: 0.0
    turn_steer_dead_band: 0.2       # a wrong-way steer under a turn command up to it is fine
                                    # (the paper: 0; EXPERIMENTS E9, E10)
    weights: {steer: 1.0, speed: 1.0, offroad: 1.0, opposite_lane: 1.0, collision: 1.0}
    enabled: {steer: true, speed: true, offroad: true, opposite_lane: true, collision: true}
