# python recipes/drive.py: drive one TownBench episode and write its video.
# Its keys, their defaults and what they allow: DriveSchema in cirl_trl/config.py.
defaults:
  - /cirl/drive@_here_
  - env: town
  - override hydra/help: cirl
  - _self_

env:
  base_env:
    config:
      task: navigation_dynamic
      pose_index: 0
      terminate_on_collision: false

hydra:
  run:
    dir: runs/drive/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
