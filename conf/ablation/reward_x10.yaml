# @package _global_
# The paper's reward-scale ablation: every reward term x 10.
env:
  transforms:
    reward:
      scale: 10.0
