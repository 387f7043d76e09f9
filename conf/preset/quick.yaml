# A smoke run of the whole pipeline: within 10 minutes on 2 CPU cores. Its numbers say the
# stages fit together, nothing about the method.
name: quick
note: "preset=quick: tiny budgets (4,000 demonstration frames, 300 imitation steps, 6,000
  RL frames, 1 pose pair per cell); these numbers are a smoke test, not a result."
model: []                   # overrides for train_il and train_rl (the network and its input)
collect_demos: [data.frames=4000]
train_il: [il.steps=300, il.eval_every_steps=150, il.max_validation_frames=500]
train_rl: [rl.total_frames=6000, rl.warmup_frames=1000, rl.critic_warmup_frames=2000,
           rl.eval.every_frames=6000, rl.replay_buffer.storage.max_size=6000]
evaluate: [poses=1, videos.per_condition=1]
extras: null                # evaluate overrides for CIRL on the paper's extra settings, or null
