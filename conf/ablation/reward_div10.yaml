# @package _global_
# The paper's reward-scale ablation: every reward term / 10.
env:
  transforms:
    reward:
      scale: 0.1
