# @package _global_
# The paper's "w/o speed" reward: the speed term r_v is switched off.
env:
  transforms:
    reward:
      enabled:
        speed: false
