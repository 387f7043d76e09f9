# python recipes/bench_rl.py: the DDPG stage's updates/s beside a plain PyTorch update of the
# same shapes, in the same process on one core (BENCHMARKS.md quotes it).
# Its keys, their defaults and what they allow: BenchRLSchema in cirl_trl/config.py.
defaults:
  - /cirl/bench_rl@_here_
  - override hydra/help: cirl
  - _self_

hydra:
  run:
    dir: runs/bench_rl/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
