# python recipes/train_a2c.py: the paper's "RL (A3C)" baseline, an advantage actor-critic
# trained from scratch on the town (camera image, speed, command) with the branched actor.
defaults:
  - env: town
  - model: cil_small
  - a2c: default
  - collector: local          # local (ParallelEnv workers) | ray (torchrl's RayCollector)
  - logger: csv              # csv | tensorboard | wandb | mlflow (torchrl's loggers)
  - override hydra/help: cirl
  - _self_

device: auto                # auto (the GPU where there is one) | cpu | cuda | cuda:<index>
num_threads: 1              # torch threads of the learner (the env workers take the cores)
weathers: [ClearNoon, WetNoon, HardRainNoon, ClearSunset]   # towns: training weathers
tasks: [straight, one_turn, navigation, navigation_dynamic]  # towns: random routes of each

hydra:
  run:
    dir: runs/train_a2c/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
