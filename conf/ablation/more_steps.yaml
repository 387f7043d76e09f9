# @package _global_
# The paper's "CIRL more simulation steps": 0.5M frames instead of 0.3M (x 5/3 of whatever
# rl.total_frames the run is given, so a sweep at a smaller budget keeps the ratio).
rl:
  frames_factor: 1.6666666666666667
