# @package _global_
# The paper's "CIRL w/ add replay" (DDPGfD): the demonstrations are loaded into replay,
# kept for the whole run, and sampled beside the agent's transitions with prioritised
# replay, a demonstration's priority raised by rl.demo_replay.demo_bonus.
rl:
  demo_replay:
    enabled: true
  replay_buffer:
    sampler:
      _target_: cirl_trl.reinforcement.replay.ProportionalSampler
      max_capacity: ${rl.replay_buffer.storage.max_size}
      alpha: 0.6                # DDPGfD / PER
      beta: 0.4
      eps: 1.0e-6
