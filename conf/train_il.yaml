# python recipes/train_il.py: the imitation stage on a demonstration data set.
defaults:
  - env: town               # its image transforms are the actor's preprocessing
  - model: cil_small
  - il: default
  - logger: csv              # csv | tensorboard | wandb | mlflow (torchrl's loggers)
  - override hydra/help: cirl
  - _self_

data_path: data/demos       # a data set written by recipes/collect_demos.py (or elsewhere)
device: auto                # auto (the GPU where there is one) | cpu | cuda | cuda:<index>
num_threads: 2              # torch threads

hydra:
  run:
    dir: runs/train_il/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
