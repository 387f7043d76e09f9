# The paper's OU exploration per action dimension (steer, throttle, brake), decaying to 0.
mu: [0.0, 0.15, 0.5]
sigma: [0.02, 0.05, 0.0]
theta: 0.15                 # pull towards mu per step
x0: 0.0                     # the process's value at each episode start
