# python recipes/pipeline.py preset=quick|default|paper: demonstrations -> imitation ->
# CIRL and the scratch baseline -> the suite for autopilot, il, rl_scratch, cirl -> report.md.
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
