# python recipes/plot_rl_curves.py '+runs={label: run_dir, ...}': learning curves on one plot.
defaults:
  - override hydra/help: cirl
  - _self_

runs: null                  # {label: a recipes/train_rl.py run directory, ...}
out: docs/rl_curves.png
title: TownBench training routes (success rate on fixed routes)

hydra:
  run:
    dir: runs/plot_rl_curves/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
