# @package hydra.help
# python recipes/<recipe>.py --help: the project's config groups, then the recipe's config.
app_name: ${hydra.job.name}
header: "${hydra.help.app_name}: a recipe of cirl_trl (CIRL on TownBench, TorchRL + Hydra)"
footer: |-
  Override a key with key=value, pick a group's option with group=option, sweep with -m
  (e.g. python recipes/train_rl.py -m +ablation=none,steer_reward_off). Hydra's own
  options: --hydra-help. Every group, torchrl's included: --info defaults-tree.
template: |-
  ${hydra.help.header}

  == The project's config groups (group=option) ==
  env            town (TownBench, the default) | gymnasium (env.id=Pendulum-v1, any
                 continuous-control env; with model=mlp)
  model          cil_small (CPU-sized branched actor) | cil_paper (CIL's, at 88 x 200) | mlp
  il             default (the imitation stage's settings)
  rl             ddpg (the imitative DDPG stage: budget, rates, replay, evaluation)
  exploration    town | gymnasium (the paper's OU noise per action)
  +ablation      none | steer_reward_off | demo_replay | more_steps | reward_x10 |
                 reward_div10 | no_speed_reward | no_offroad_collision_reward
  preset         quick | default | paper (recipes/pipeline.py)
  logger         csv (default) | tensorboard | wandb | mlflow (torchrl's loggers)
  collector      local (ParallelEnv workers, default) | ray (torchrl's RayCollector)
  hydra/launcher local (joblib, parallel jobs) | slurm (submitit) | ray_cluster (with -m)
  device=        auto | cpu | cuda | cuda:<index> (train_il, train_rl)

  == This recipe's config ==
  $CONFIG
  ${hydra.help.footer}
