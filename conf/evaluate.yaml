# python recipes/evaluate.py policy=...: a policy on the CoRL2017 suite (or part of it).
defaults:
  - env: town               # the town settings; a checkpoint brings its own image transforms
  - _self_
  - scope: full             # full: the suite below | probe: the experiments' 96-episode probe
  - override hydra/help: cirl

policy: autopilot           # autopilot | mp_oracle (MP's rules on true labels) | a shipped policy
                            # (cirl_trl/benchmark/shipped/manifest.json: il, cirl) | a checkpoint:
                            # train_il's best.pt, an RL actor.pt, train_perception's perception.pt (mp)
control: cil                # an actor's controls: cil, through the rules of CIL's released agent
                            # (models/control.py; EXPERIMENTS E18) | raw: as the net outputs them;
                            # the RL baselines from scratch always raw (untrained speed heads)
conditions: [training, new_town, new_weather, new_town_weather]
                            # or the paper's extras: new_path, new_town_path2, new_weather2,
                            # new_town_weather2 (its Table 3), weathers_town1, weathers_town2 (Table 4)
tasks: [straight, one_turn, navigation, navigation_dynamic]
poses: 25                   # pose pairs per task (CoRL2017: 25)
weathers: null              # null: each condition's weathers; or a list that replaces them
weathers_per_condition: null  # null: all of them; N: the first N of each condition's set
nocrash: false              # true: any collision fails the episode (the NoCrash protocol)
workers: 2                  # processes driving episodes, each with its own copy of the policy
envs_per_worker: 25         # towns one process drives together
seed: 0                     # episode i is seeded seed + i
videos:
  per_condition: 2          # episodes recorded per condition (0: none), to videos/
  frame_every: 5            # one frame in this many steps (10 fps driving)

hydra:
  run:
    dir: runs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
