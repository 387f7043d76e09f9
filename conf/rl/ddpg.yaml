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
  foreach: true               # one fused step over all tensors: ~30 % faster on a CPU
critic_optimizer:
  foreach: true
replay_buffer:
  sampler:                    # uniform; +ablation=demo_replay: prioritised
    _target_: torchrl.data.replay_buffers.RandomSampler
