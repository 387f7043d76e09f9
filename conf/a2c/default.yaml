# The paper's "RL (A3C)" baseline as synchronous advantage actor-critic (A2C: A3C's update
# with the workers' experience gathered into one batch), from torchrl's own config nodes
# (torchrl.trainers.algorithms.configs): the A2C loss, the GAE value estimator and Adam.
# The policy and the critic come from the model group (cirl_trl/reinforcement/a2c.py).
# Reward: CIRL's (env.transforms.reward, CIRLReward), not the CARLA paper's five-term reward,
# so this row and the DDPG rows differ only in the learning algorithm.
defaults:
  - /loss@loss: a2c
  - /value@value_estimator: gae
  - /optimizer@optimizer: adam
  - _self_

total_frames: 120000          # env steps: ~16 min on 2 cores (~155 frames/s of collection and
                              # updates, BENCHMARKS.md); the paper's A3C: 10M. Raise it and
                              # rerun in the run directory to extend a run
workers: 2                    # env processes (one per core)
envs_per_worker: 8            # towns stepped together in each process: 16 envs in all
steps_per_batch: 16           # env steps per env between two updates (A3C: 20; 16 x 16 = 256
                              # frames an update)
seed: 0
init_std: [0.3, 0.2, 0.2]     # initial std of the Gaussian policy (steer, throttle, brake); a
                              # learned state-independent log-std from there
min_std: 0.02                 # floor of the policy's std, so the entropy bonus stays defined
value_cells: [256]            # hidden widths of each command's value head
max_grad_norm: 1.0            # clip of the whole gradient's L2 norm before each Adam step
lr_decay: linear              # linear: the learning rate falls linearly to 0 over the run | none
nonfinite: stop               # a NaN/Inf loss or gradient: stop naming the update | skip it

loss:
  entropy_coeff: 0.01         # A3C's entropy bonus
  critic_coeff: 0.5           # the value loss's weight in the shared encoder's gradient
  loss_critic_type: smooth_l1 # robust to CIRL's large per-step rewards (up to 35 km/h a step)
  functional: false           # plain modules: the policy and the critic share the encoder
value_estimator:
  gamma: 0.9                  # CIRL's discount (as the DDPG rows), not A3C's 0.99
  lmbda: 0.95                 # GAE's lambda (1: the n-step return of the batch)
  average_gae: true           # advantages standardised per batch: CIRL's rewards are large
optimizer:
  lr: 3.0e-4
  eps: 1.0e-5
  foreach: true

eval:
  every_frames: 30000         # before the first update, then every this many and at the end
  poses: [0, 1, 2, 3, 4, 5]   # pose pairs of each task, in the training town
  tasks: [straight, one_turn]
  weather: ClearNoon
  episodes: 10                # gym envs: episodes per evaluation
  video: false                # towns: one episode of the first route per evaluation (eval/video)
  video_frame_every: 2
