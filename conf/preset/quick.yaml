# A smoke run of the whole pipeline: within 10 minutes on 2 CPU cores. Its numbers say the
# stages fit together, nothing about the method. No videos: four a method cost about 40 s
# (preset=default records them). The keys not set here are preset=default's (PresetSchema).
defaults:
  - /cirl/preset@_here_
  - _self_

name: quick
note: "preset=quick: tiny budgets (8,000 demonstration frames, 1,500 imitation steps, 4,000
  DDPG and 2,048 A2C frames, 240 perception frames, 1 pose pair and 1 weather per cell, no
  videos); these numbers are a smoke test, not a result."
collect_demos: [data.frames=8000]   # with 1,500 steps: IL completes Straight (EXPERIMENTS E15)
# the weights' average over the last ~100 steps of 1,500 (the default's 1,000 of 20,000)
train_il: [il.steps=1500, il.eval_every_steps=500, il.max_validation_frames=500,
           il.ema_decay=0.99]
train_rl: [rl.total_frames=4000, rl.warmup_frames=1000, rl.critic_warmup_frames=2000,
           rl.eval.every_frames=4000, rl.replay_buffer.storage.max_size=4000,
           "rl.eval.poses=[0,1]"]
train_a2c: [a2c.total_frames=2048, a2c.eval.every_frames=2048, "a2c.eval.poses=[0]",
            "a2c.eval.tasks=[straight]"]
train_perception: [frames=240, every_k=3, eval_frames=24, envs_per_worker=2, steps=60,
                   eval_every_steps=60, warmup_steps=10]
evaluate: [poses=1, weathers_per_condition=1, videos.per_condition=0]
rl_seeds: []               # more RL seeds of CIRL, each scored on the probe with IL and CIRL: none here
