# TownBench on the forward camera (issue 17), sized to run within about two hours on 2 CPU
# cores: the four rows of Table 1 that matter here (the RL baselines from scratch stay at
# 0-3 % on the top-down camera), the default's demonstrations, imitation and RL stage, and
# every cell scored on its first 10 pose pairs of 25.
defaults:
  - /cirl/preset@_here_
  - _self_

name: forward
note: "preset=forward: the forward camera (88 x 200, the whole frame as the crop); 100,000
  demonstration frames, 20,000 imitation steps, 0.1M RL frames for CIRL (the default's), no
  RL baselines from scratch, 10 pose pairs of 25 in every cell."
camera: forward
methods: [autopilot, mp, il, cirl]
evaluate: [poses=10]
rl_seeds: []
