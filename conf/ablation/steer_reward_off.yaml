# @package _global_
# The paper's "CIRL w/o steer reward": the abnormal-steer term r_s is switched off.
env:
  transforms:
    reward:
      enabled:
        steer: false
