# @package _global_
# The paper's "w/o off-road & collision" reward: the off-road term r_r and the collision
# term r_d are switched off (the opposite-lane term r_o stays; the paper names only these two).
env:
  transforms:
    reward:
      enabled:
        offroad: false
        collision: false
