# python recipes/evaluate.py policy=...: a policy on the CoRL2017 suite (or part of it).
defaults:
  - env: town               # its image transforms feed a learned policy
  - _self_

policy: autopilot           # autopilot, an imitation checkpoint or an RL actor.pt
conditions: [training, new_town, new_weather, new_town_weather]
tasks: [straight, one_turn, navigation, navigation_dynamic]
poses: 25                   # pose pairs per task (CoRL2017: 25)
weathers: null              # null: each condition's weathers; or a list that replaces them
nocrash: false              # true: any collision fails the episode
workers: 2                  # processes stepping towns
envs_per_worker: 50         # towns per process: a whole cell (100 episodes) at once
seed: 0

hydra:
  run:
    dir: runs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
