# @package _global_
# The paper's RL stage to the letter where TownBench's defaults differ (README, "Deviations
# from the paper"): the OU brake mean 0.5 and steer sigma 0.02, any wrong-way steer under a
# turn penalised, no imitation anchor, actor lr 1e-5, no critic warm-up, 0.3M frames, each
# batch collected by the actor of that moment and then learned from (two env workers of 8
# towns).
rl:
  total_frames: 300000
  collect_during_updates: false
  workers: 2
  envs_per_worker: 8
  exploration:
    mu: [0.0, 0.15, 0.5]
    sigma: [0.02, 0.05, 0.0]
  anchor_weight: 0.0
  critic_warmup_frames: 0
  actor_optimizer:
    lr: 1.0e-5
env:
  transforms:
    reward:
      turn_steer_dead_band: 0.0
