# torchrl's RayCollector: remote collectors, each with its own training env (rl.envs_per_worker
# towns) and a copy of the policy; the learner stays here. pip install -e '.[ray]'
backend: ray
num_collectors: 2             # remote collectors; they share each batch's frames
num_cpus: 1                   # per remote collector
num_gpus: 0
memory_gb: null               # per remote collector; null: Ray's default
address: null                 # null: start a local cluster of cluster_cpus; "auto" or
                              # "ray://host:10001": join a running one
cluster_cpus: 2
