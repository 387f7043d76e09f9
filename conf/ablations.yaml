# python recipes/ablations.py il_checkpoint=...: the paper's ablations as one Hydra sweep
# (train_rl.py -m +ablation=...), each run scored on One turn in the four conditions, then
# ablations.md with the analogues of the paper's Tables 5 and 7.
defaults:
  - override hydra/help: cirl
  - _self_

names: [none, steer_reward_off, demo_replay, more_steps, reward_x10, reward_div10,
        no_speed_reward, no_offroad_collision_reward]     # conf/ablation/<name>.yaml
il_checkpoint: null         # the imitation actor every run starts from (required)
demos: data/demos           # the demonstrations demo_replay loads
train_rl: []                # overrides for every run, e.g. a budget: [rl.total_frames=50000]
evaluate: ["tasks=[one_turn]", videos.per_condition=0]

hydra:
  run:
    dir: runs/ablations/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
