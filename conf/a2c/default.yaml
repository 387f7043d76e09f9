# The paper's "RL (A3C)" baseline as synchronous advantage actor-critic (A2C: A3C's update
# with the workers' experience gathered into one batch), from torchrl's own config nodes
# (torchrl.trainers.algorithms.configs): the A2C loss, the GAE value estimator and Adam.
# The policy and the critic come from the model group (cirl_trl/reinforcement/a2c.py).
# Reward: CIRL's (env.transforms.reward, CIRLReward), not the CARLA paper's five-term reward,
# so this row and the DDPG rows differ only in the learning algorithm.
# The stage's own keys, their defaults and what they allow: A2CSchema in cirl_trl/config.py.
# Below: only torchrl's settings beside them.
defaults:
  - /loss@loss: a2c
  - /value@value_estimator: gae
  - /optimizer@optimizer: adam
  - /cirl/a2c@_here_
  - _self_

loss:
  loss_critic_type: smooth_l1 # robust to CIRL's large per-step rewards (up to 35 km/h a step)
  functional: false           # plain modules: the policy and the critic share the encoder
value_estimator:
  average_gae: true           # advantages standardised per batch: CIRL's rewards are large
optimizer:
  eps: 1.0e-5
  foreach: true
