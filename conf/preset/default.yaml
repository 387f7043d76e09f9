# The real result on a CPU: the recipes' own defaults (100k demonstration frames, 20,000
# imitation steps, 0.1M RL frames for CIRL and for the scratch baseline), the full suite.
# These are the defaults of PresetSchema (cirl_trl/config.py: every key and what it allows);
# the other presets change some of them.
defaults:
  - /cirl/preset@_here_
