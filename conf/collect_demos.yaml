# python recipes/collect_demos.py: the expert's demonstrations, written to data.path.
# Rerun it to resume a stopped collection; raise data.frames (or data.hours) to extend it.
defaults:
  - env: town
  - override hydra/help: cirl
  - _self_

data:
  path: data/demos          # the data set directory, relative to where you run it
  frames: 100000            # size in frames at 10 fps (2.8 h; the paper: 14 h = 504,000)...
  hours: null               # ...or in hours of driving (then set frames: null)

collection:
  workers: 2                # processes: one per core
  envs_per_worker: 4        # towns stepped together in each process
  steps_per_batch: 50       # policy steps per env between two writes
  seed: 0

town: town1                 # demonstrations come from the training town only
weathers: [ClearNoon, WetNoon, HardRainNoon, ClearSunset]   # CoRL2017's training weathers
tasks: [navigation, navigation_dynamic]   # random routes, without and with traffic

perturbation:               # CIL-style noise injection on the steer
  fraction: 0.15            # of the driving time
  duration_s: [0.5, 2.0]
  peak_steer: [0.2, 0.6]

stops:                      # induced stops, so the data has starts from rest (EXPERIMENTS E13)
  every_s: 0.0              # mean driving time between two [s]; 0: none
  hold_s: [0.5, 3.0]        # standing time before the release
  min_speed_kmh: 10.0       # only stops from driving

hydra:
  run:
    dir: runs/collect_demos/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
