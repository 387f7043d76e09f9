# python recipes/drive.py: drive one TownBench episode and write its video.
defaults:
  - env: town
  - override hydra/help: cirl
  - _self_

driver: autopilot         # autopilot (privileged route follower) | random
seed: 0
max_steps: 2000           # policy steps, at 10 per simulated second
frame_every: 2            # keep every n-th step in the video
video: episode.gif        # written in the run directory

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
