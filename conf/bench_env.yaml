# python recipes/bench_env.py: the world's throughput table (BENCHMARKS.md quotes it).
defaults:
  - override hydra/help: cirl
  - _self_

camera:                  # the top-down camera's size for every figure but (c') and (h)
  height_px: 80
  width_px: 96
stock_steps: 600         # (a) highway-env intersection-v0 is slow: fewer steps suffice
town_steps: 5000         # (b) and (c)
collector_frames: 8000   # (d)
num_envs: 8              # towns per TownBatchEnv in (d)
camera_frames: 2000      # (g), (h): frames each camera renders alone (timed: the render only)
scoring_envs: 25         # (e), (f): towns of one scoring batch (evaluate.yaml's envs_per_worker)
scoring_steps: 200       # steps of them all
seed: 0
output: bench_env.json   # written in the run directory

hydra:
  run:
    dir: runs/bench_env/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
