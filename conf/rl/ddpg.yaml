# CIRL's imitative DDPG (Liang et al. 2018, implementation settings), built from torchrl's
# own config nodes (torchrl.trainers.algorithms.configs): loss, target-net updater, Adam
# optimisers, replay buffer, storage and sampler. The networks come from the model group.
# The stage's own keys (budget, rates, replay, evaluation, exploration), their defaults and
# what they allow: RLSchema in cirl_trl/config.py. Below: only torchrl's settings beside them.
defaults:
  - /loss@loss: ddpg
  - /target_net_updater@target_net_updater: soft
  - /optimizer@actor_optimizer: adam
  - /optimizer@critic_optimizer: adam
  - /replay_buffer@replay_buffer: tensordict
  - /storage@replay_buffer.storage: lazy_tensor
  - /cirl/rl@_here_
  - _self_

loss:
  delay_actor: true           # target actor and target critic, as DDPG
  delay_value: true
  loss_function: l2
target_net_updater:
  _target_: cirl_trl.reinforcement.learner.FlatSoftUpdate  # torchrl's SoftUpdate in one
                              # foreach step (the same update; BENCHMARKS.md)
actor_optimizer:
  fused: true                 # one kernel over all tensors: 1.2 ms a step against foreach's
critic_optimizer:             # 3.1 on a CPU, the same update to rounding (BENCHMARKS.md)
  fused: true
replay_buffer:
  storage:                    # torchrl's, a sampled batch read by index_select (BENCHMARKS.md)
    _target_: cirl_trl.reinforcement.replay.GatherTensorStorage
  sampler:                    # uniform; +ablation=demo_replay: prioritised
    _target_: torchrl.data.replay_buffers.RandomSampler
