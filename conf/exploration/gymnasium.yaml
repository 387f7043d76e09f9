# OU exploration for env=gymnasium: zero-mean, the same in every action dimension (theta and
# x0 as the town's: ExplorationSchema in cirl_trl/config.py).
mu: 0.0
sigma: 0.2
