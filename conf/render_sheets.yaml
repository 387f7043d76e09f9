# python recipes/render_sheets.py: the PNG sheets under docs/ (every weather, every town).
defaults:
  - override hydra/help: cirl
  - _self_

out_dir: docs
weather_view:            # where the weather sheet's camera stands
  town: town1
  task: navigation_dynamic
  pose_index: 2
  terminate_on_collision: false
seed: 0
warmup_steps: 20         # drive this many steps before taking the picture
forward_steps: [10, 30, 50]  # the forward camera sheet's moments (steps into the same drive)

hydra:
  run:
    dir: runs/render_sheets/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
