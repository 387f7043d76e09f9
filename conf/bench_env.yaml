# python recipes/bench_env.py: the world's throughput table (BENCHMARKS.md quotes it).
# Its keys, their defaults and what they allow: BenchEnvSchema in cirl_trl/config.py.
defaults:
  - /cirl/bench_env@_here_
  - override hydra/help: cirl
  - _self_

hydra:
  run:
    dir: runs/bench_env/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
