# The real result on a CPU: the recipes' own defaults (100k demonstration frames, 20,000
# imitation steps, 0.1M RL frames for CIRL and for the scratch baseline), the full suite.
name: default
note: null
camera: top_down            # top_down | forward: every stage on that camera (forward: its whole
                            # 88 x 200 frame as the crop, the actors' image_shape [3, 88, 200])
model: []
collect_demos: []
train_il: []
train_rl: []
train_a2c: []              # the A2C row's budget: the recipe's default (120k frames)
train_perception: []
evaluate: []
extras: null
rl_seeds: [1, 2]           # CIRL's RL stage again with these rl.seed values, from the same imitation
                           # checkpoint; IL, CIRL and each seed scored on the probe (report.md)
