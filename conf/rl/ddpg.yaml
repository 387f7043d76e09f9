# CIRL's imitative DDPG (Liang et al. 2018, implementation settings), built from torchrl's
# own config nodes (torchrl.trainers.algorithms.configs): loss, target-net updater, Adam
# optimisers, replay buffer, storage and sampler. The networks come from the model group.
defaults:
  - /loss@loss: ddpg
  - /target_net_updater@target_net_updater: soft
  - /optimizer@actor_optimizer: adam
  - /optimizer@critic_optimizer: adam
  - /replay_buffer@replay_buffer: tensordict
  - /storage@replay_buffer.storage: lazy_tensor
  - _self_

total_frames: 100000          # env steps (the paper: 0.3M simulation steps, 12 h at 10 fps; here
                              # 0.3M scored no better than 0.1M, EXPERIMENTS E25)
frames_factor: 1.0            # the run drives total_frames x this (+ablation=more_steps: 5/3)
warmup_frames: 2000           # collected before the first update
critic_warmup_frames: 20000   # collected before the actor's first update: until then only the
                              # critic learns, so an untrained critic cannot drag the actor
                              # away from the imitation policy (not in the paper; 0: off)
anchor_weight: 4.0            # the actor's loss also pulls it towards the imitation actor it
                              # started from (TD3+BC-style, x mean |Q|; init=il only; not in the
                              # paper: 0; EXPERIMENTS E8, E10)
anchor_action_weights: [1.0, 1.0, 1.0]  # the anchor's pull on steer, throttle, brake (x anchor_weight)
updates_per_frame: 0.25       # gradient updates per collected env frame (x batch 256: 64
                              # samples per frame; 100k frames -> 25k updates)
encoder: frozen               # frozen: imitation encoder in the env pipeline | finetune: train all
control: cil                  # init=il: the collector and the evaluations drive the actor through
                              # CIL's agent rules, as scoring does (models/control.py) | raw;
                              # init=scratch drives raw (its speed head is never trained)
critic_cells: [256, 256]      # hidden widths of the critic head
workers: 2                    # env processes (one per core)
envs_per_worker: 8            # towns stepped together in each process
steps_per_batch: 5            # env steps per env between two rounds of updates
seed: 0
checkpoint_replay: true       # the replay buffer is saved with every checkpoint, so a resumed run
                              # goes on with it (frozen encoder: ~1.1 KB a transition)
nonfinite: stop               # a NaN/Inf loss or gradient: stop naming the update | skip it

loss:
  gamma: 0.9                  # the paper's discount
  delay_actor: true           # target actor and target critic, as DDPG
  delay_value: true
  loss_function: l2
target_net_updater:
  _target_: cirl_trl.reinforcement.learner.FlatSoftUpdate  # torchrl's SoftUpdate in one
                              # foreach step (the same update; BENCHMARKS.md)
  tau: 0.001                  # DDPG's soft target update
actor_optimizer:
  lr: 1.0e-6                  # the paper: 1e-5. On TownBench 1e-5 drives the actor off the
                              # imitation policy within ~1-2k updates (success on the eval
                              # routes 58 % -> 0 %, README); 1e-6 keeps it (measured)
  foreach: true               # one fused step over all tensors: ~30 % faster on a CPU
critic_optimizer:
  lr: 1.0e-3
  foreach: true
lr_decay: linear              # linear: learning rates fall linearly to 0 over the run | none
replay_buffer:
  batch_size: 256
  sampler:                    # uniform; +ablation=demo_replay: prioritised
    _target_: torchrl.data.replay_buffers.RandomSampler
  storage:
    max_size: 300000          # transitions; frozen encoder: ~1.1 KB each (features, not images)

demo_replay:                  # the DDPGfD ablation: +ablation=demo_replay
  enabled: false
  data_path: data/demos
  priority_eps: 1.0e-3        # every transition's priority floor
  demo_bonus: 1.0             # extra priority of a demonstration (DDPGfD's epsilon_D)

eval:
  every_frames: 25000         # and at the end
  poses: [0, 1, 2, 3, 4, 5]   # pose pairs of each task, in the training town
  tasks: [straight, one_turn]
  weather: ClearNoon
  episodes: 10                # gym envs: episodes per evaluation
  video: false                # towns: one episode of the first route per evaluation, through
                              # torchrl's VideoRecorder to the logger (eval/video)
  video_frame_every: 2        # one frame in this many steps
