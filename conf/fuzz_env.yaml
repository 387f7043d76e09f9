# python recipes/fuzz_env.py: random and adversarial driving over every town, task and
# weather, the simulator's invariants checked at every step; writes fuzz.json.
defaults:
  - override hydra/help: cirl
  - _self_

steps: 200000               # env steps in all
chunk_steps: 5000           # steps per job; job i is seeded seed + i
max_episode_steps: 600      # an episode stops here, so that many settings are met
workers: 2                  # processes (one per core)
seed: 0
towns: [town1, town2]
tasks: [straight, one_turn, navigation, navigation_dynamic]
weathers: [ClearNoon, CloudyNoon, WetNoon, WetCloudyNoon, MidRainyNoon, HardRainNoon,
           SoftRainNoon, ClearSunset, CloudySunset, WetSunset, WetCloudySunset,
           MidRainSunset, HardRainSunset, SoftRainSunset]

hydra:
  run:
    dir: runs/fuzz_env/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
