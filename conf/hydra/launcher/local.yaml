# @package hydra.launcher
# Local parallel sweeps (hydra-joblib-launcher): -m ... hydra/launcher=local
# Each job is its own process; give each a share of the cores (rl.workers=1 with n_jobs=2).
defaults:
  - joblib
n_jobs: 2                   # jobs at once
backend: loky               # processes (a job spawns its own env workers)
