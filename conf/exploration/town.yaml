# OU exploration per action dimension (steer, throttle, brake), decaying to 0: the paper's,
# but for the brake mean (the paper: 0.5, which holds an exploring car still while the
# exploration rate is above ~0.94; README "Deviations from the paper", EXPERIMENTS E6, E10).
mu: [0.0, 0.15, 0.0]
sigma: [0.02, 0.05, 0.0]
theta: 0.15                 # pull towards mu per step
x0: 0.0                     # the process's value at each episode start
