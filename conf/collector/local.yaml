# The env workers in a ParallelEnv on this machine (rl.workers processes), one torchrl Collector.
backend: local
