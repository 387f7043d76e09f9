# python recipes/train_rl.py: CIRL's DDPG stage from the imitation actor (or from scratch).
defaults:
  - env: town
  - model: cil_small
  - rl: ddpg
  - exploration@rl.exploration: ${env}   # the OU noise that suits the env's actions
  - collector: local          # local (ParallelEnv workers) | ray (torchrl's RayCollector)
  - logger: csv              # csv | tensorboard | wandb | mlflow (torchrl's loggers)
  - override hydra/help: cirl
  - _self_

init: il                    # il: the actor starts from il_checkpoint (CIRL) | scratch: RL baseline
il_checkpoint: null         # an imitation checkpoint, e.g. runs/train_il/<run>/checkpoints/best.pt
device: auto                # auto (the GPU where there is one) | cpu | cuda | cuda:<index>
num_threads: 1              # torch threads of the learner: small nets update faster on one
weathers: [ClearNoon, WetNoon, HardRainNoon, ClearSunset]   # towns: training weathers
tasks: [straight, one_turn, navigation, navigation_dynamic]  # towns: random routes of each

hydra:
  run:
    dir: runs/train_rl/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
