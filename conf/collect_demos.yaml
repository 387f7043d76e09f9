# python recipes/collect_demos.py: the expert's demonstrations, written to data.path.
# Rerun it to resume a stopped collection; raise data.frames (or data.hours) to extend it.
# Its keys, their defaults and what they allow: CollectDemosSchema in cirl_trl/config.py.
defaults:
  - /cirl/collect_demos@_here_
  - env: town
  - override hydra/help: cirl
  - _self_

hydra:
  run:
    dir: runs/collect_demos/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
