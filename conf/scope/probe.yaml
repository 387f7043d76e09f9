# @package _global_
# The probe every learning experiment is scored on (EXPERIMENTS.md): 96 episodes, all four
# tasks in the training town and the new town, pose pairs 0-5, the first two weathers of
# the training set; about 2 minutes on 2 cores for a policy that succeeds.
conditions: [training, new_town]
tasks: [straight, one_turn, navigation, navigation_dynamic]
poses: 6
weathers_per_condition: 2
videos:
  per_condition: 0
hydra:
  run:
    dir: runs/probe/${now:%Y-%m-%d_%H-%M-%S}
