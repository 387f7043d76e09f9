# The imitation stage (CIL's training recipe, sized for a CPU).
steps: 20000                # optimiser steps (6,000 under-trained: issue 15, EXPERIMENTS E2)
batch_size: 120             # CIL: 120
sampling: command           # command: each command equally likely (EXPERIMENTS E2) | uniform
brake_share: null           # within each command, this share of a batch is frames where the
                            # expert brakes (null: as they come, ~1 in 10; EXPERIMENTS E23)
lr: 2.0e-4                  # Adam, CIL: 0.0002
weight_decay: 0.0
lr_decay_steps: 8000        # CIL halves the learning rate every 50,000 steps
lr_decay_factor: 0.5
loss_weights:               # CIL's weighted L2: steer 0.5, gas 0.45, brake 0.05 (+ speed)
  steer: 0.5
  throttle: 0.45
  brake: 0.05
  speed: 0.05
exclude_perturbed: true     # leave the steps under noise injection out, as CIL
validation_fraction: 0.1    # of the episodes
split_seed: 0               # which episodes are held out; apart from seed, so seeds share one split
max_validation_frames: 4000
eval_every_steps: 500
log_every_steps: 50
seed: 0
nonfinite: stop             # a NaN/Inf loss or gradient: stop naming the step | skip the batch
augment:                    # photometric augmentation, for weathers never seen
  enabled: true
  probability: 0.8
  brightness: 0.3
  contrast: 0.3
  colour: 0.15
  noise_std: 0.02
