# @package hydra.launcher
# Sweeps on a Ray cluster (hydra-ray-launcher): -m ... hydra/launcher=ray_cluster
# ray.init.address: null starts a local cluster; "auto" joins the one this node belongs to.
defaults:
  - ray
ray:
  init:
    address: null
  remote:
    num_cpus: 2             # per job
    num_gpus: 0
