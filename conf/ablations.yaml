# python recipes/ablations.py il_checkpoint=...: the paper's ablations as one Hydra sweep
# (train_rl.py -m +ablation=...), each run scored on One turn in the four conditions, then
# ablations.md with the analogues of the paper's Tables 5 and 7.
# Its keys, their defaults and what they allow: AblationsSchema in cirl_trl/config.py.
defaults:
  - /cirl/ablations@_here_
  - override hydra/help: cirl
  - _self_

hydra:
  run:
    dir: runs/ablations/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
