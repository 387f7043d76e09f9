# OU exploration for env=gymnasium: zero-mean, the same in every action dimension.
mu: 0.0
sigma: 0.2
theta: 0.15
x0: 0.0
