# python recipes/plot_rl_curves.py '+runs={label: run_dir, ...}': learning curves on one plot.
# Its keys, their defaults and what they allow: PlotRLCurvesSchema in cirl_trl/config.py.
defaults:
  - /cirl/plot_rl_curves@_here_
  - override hydra/help: cirl
  - _self_

hydra:
  run:
    dir: runs/plot_rl_curves/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
