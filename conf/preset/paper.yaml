# The paper's sizes: CIL's 88 x 200 network, 14 h of demonstrations (504,000 frames at
# 10 fps), the paper's actor learning rate, and its extra settings (Tables 3 and 4).
# Sized for a GPU machine; on 2 CPU cores it takes days. The keys not set here are
# preset=default's (PresetSchema in cirl_trl/config.py).
defaults:
  - /cirl/preset@_here_
  - _self_

name: paper
model: [model=cil_paper, env.transforms.crop.out_height=88, env.transforms.crop.out_width=200]
collect_demos: [data.frames=504000]
train_il: [il.steps=60000, il.lr_decay_steps=10000]
train_rl: [rl.actor_optimizer.lr=1.0e-5]
train_scratch: []          # the scratch baseline at the paper's rate too
train_a2c: [a2c.total_frames=10000000]   # the CARLA paper's A3C budget
extras: ["conditions=[new_town_path2,new_town_weather2,new_path,new_weather2,weathers_town1,weathers_town2]",
         "tasks=[navigation,navigation_dynamic]"]
rl_seeds: []               # more RL seeds of CIRL, each scored on the probe with IL and CIRL: none here
