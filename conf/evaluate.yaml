# python recipes/evaluate.py policy=...: a policy on the CoRL2017 suite (or part of it).
# Its keys, their defaults and what they allow: EvaluateSchema in cirl_trl/config.py.
defaults:
  - /cirl/evaluate@_here_
  - env: town               # the town settings; a checkpoint brings its own image transforms
  - _self_
  - scope: full             # full: the suite | probe: the experiments' 96-episode probe
  - override hydra/help: cirl

hydra:
  run:
    dir: runs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
