# python recipes/bench_rl.py: the DDPG stage's updates/s beside a plain PyTorch update of the
# same shapes, in the same process on one core (BENCHMARKS.md quotes it).
defaults:
  - override hydra/help: cirl
  - _self_

train_rl: []             # overrides of the RL stage (conf/train_rl.yaml) whose update is measured
updates: 60              # timed updates of each, per round
rounds: 12               # the two take turns, round by round, so a busy moment hits both alike;
                         # the ratio printed is the median of the rounds' ratios
buffer_frames: 20000     # random transitions in each storage (the stage's layout)
seed: 0
output: bench_rl.json    # written in the run directory

hydra:
  run:
    dir: runs/bench_rl/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
