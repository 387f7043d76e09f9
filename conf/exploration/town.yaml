# OU exploration per action dimension (steer, throttle, brake), decaying to 0: the paper's,
# but for the brake mean (the paper: 0.5, which holds an exploring car still while the
# exploration rate is above ~0.94; EXPERIMENTS E6, E10) and the steer sigma (the paper: 0.02,
# here 0.06, so the critic sees what the steer does; E61). README "Deviations from the paper".
# These are the defaults of ExplorationSchema (cirl_trl/config.py): nothing to change here.
{}
