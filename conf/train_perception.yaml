# python recipes/train_perception.py: the modular pipeline's segmentation net (MP baseline).
# Rerun with the same hydra.run.dir to resume; the labelled frames in frames/ are reused.
# Its keys, their defaults and what they allow: PerceptionSchema in cirl_trl/config.py.
defaults:
  - /cirl/train_perception@_here_
  - env: town                # its camera (env.base_env.config.camera) is the one labelled
  - logger: csv              # csv | tensorboard | wandb | mlflow (torchrl's loggers)
  - override hydra/help: cirl
  - _self_

device: auto                # auto (the GPU where there is one) | cpu | cuda | cuda:<index>
num_threads: 2              # torch threads

hydra:
  run:
    dir: runs/train_perception/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
