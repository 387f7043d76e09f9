# python recipes/train_perception.py: the modular pipeline's segmentation net (MP baseline).
# Rerun with the same hydra.run.dir to resume; the labelled frames in frames/ are reused.
defaults:
  - env: town                # its camera (env.base_env.config.camera) is the one labelled
  - logger: csv              # csv | tensorboard | wandb | mlflow (torchrl's loggers)
  - override hydra/help: cirl
  - _self_

# -- labelled frames: the autopilot drives random routes, the camera labels its pixels ----
frames: 6000                # training frames: town1 under the four training weathers
every_k: 5                  # keep every k-th step of each car (10 steps per simulated second)
tasks: [navigation_dynamic]  # random routes with the task's traffic (vehicles, pedestrians)
eval_frames: 400            # held-out frames per CoRL2017 condition (training, new_town, ...)
workers: 2                  # collection processes: one per core
envs_per_worker: 4          # towns stepped together in each process
perturbation:               # CIL-style steering noise, so the car is also seen off its line
  fraction: 0.2             # of the driving time
  duration_s: [0.5, 2.0]
  peak_steer: [0.2, 0.6]

# -- the net and its training ------------------------------------------------------------
model:
  channels: [8, 16, 32, 64]  # widths at 1, 1/2, 1/4, 1/8 of the camera's resolution
steps: 1500                 # optimiser steps
batch_size: 32
lr: 0.003                   # Adam; linear warm-up, then cosine decay to 1 %
warmup_steps: 100
weight_decay: 0.0
class_weight_power: 0.5     # cross-entropy weight of a class: frequency ** -power (0: plain)
augment:                    # photometric augmentation, for weathers never seen
  enabled: true
  probability: 0.8
  brightness: 0.3
  contrast: 0.3
  colour: 0.15
  noise_std: 0.02
eval_every_steps: 250       # eval/mean_iou (held-out training-condition frames), last.pt
log_every_steps: 50         # train/loss, time/samples_per_s
nonfinite: stop             # stop | skip: a non-finite loss or gradient
seed: 0
device: auto                # auto (the GPU where there is one) | cpu | cuda | cuda:<index>
num_threads: 2              # torch threads

hydra:
  run:
    dir: runs/train_perception/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
