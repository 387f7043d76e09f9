# python recipes/draw_pose_pairs.py town=town2: a town's benchmark pose pairs, drawn and
# written beside the code that reads them. Its keys, their defaults and what they allow:
# DrawPosePairsSchema in cirl_trl/config.py.
defaults:
  - /cirl/draw_pose_pairs@_here_
  - override hydra/help: cirl
  - _self_

hydra:
  run:
    dir: runs/draw_pose_pairs/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
