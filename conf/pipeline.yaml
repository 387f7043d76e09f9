# python recipes/pipeline.py preset=quick|default|paper: demonstrations -> imitation ->
# CIRL, the DDPG-from-scratch and A2C baselines, MP's perception -> the suite for autopilot,
# mp, il, rl_scratch, rl_a3c, cirl -> report.md.
# Rerun with the same hydra.run.dir to pick up a stopped run: finished stages are skipped.
defaults:
  - preset: default
  - override hydra/help: cirl
  - _self_

hydra:
  run:
    dir: runs/pipeline/${preset.name}_${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
