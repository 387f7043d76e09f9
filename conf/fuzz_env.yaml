# python recipes/fuzz_env.py: random and adversarial driving over every town, task and
# weather, the simulator's invariants checked at every step; writes fuzz.json.
# Its keys, their defaults and what they allow: FuzzSchema in cirl_trl/config.py.
defaults:
  - /cirl/fuzz_env@_here_
  - override hydra/help: cirl
  - _self_

hydra:
  run:
    dir: runs/fuzz_env/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
