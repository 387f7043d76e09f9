# TownBench through torchrl: hydra.utils.instantiate(cfg.env) gives a ready TransformedEnv.
# base_env.config is the town's settings, TownEnv.default_config() (their defaults, units and
# allowed values: TownSchema in cirl_trl/envs/town_schema.py); transforms.crop's keys are
# CropSchema's (cirl_trl/config.py). The transforms run in the order written here, so this
# file comes first in the defaults list and the schemas fill in its nodes.
defaults:
  - _self_
  - /cirl/town@base_env.config
  - /cirl/crop@transforms.crop

_target_: cirl_trl.envs.torchrl_env.make_env
base_env:
  _target_: cirl_trl.envs.torchrl_env.make_town_env
  num_envs: 1                       # towns stepped together in this process (batch size)
transforms:
  image:                            # uint8 H x W x 3 -> float C x H x W in [0, 1]
    _target_: torchrl.envs.transforms.ToTensorImage
    in_keys: [image]
  crop:                             # keep what lies ahead, as CIL crops CARLA's frames
    _target_: cirl_trl.transforms.CropResize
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
