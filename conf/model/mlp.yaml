# An MLP actor for flat-observation envs (env=gym): observation -> tanh into the action bounds.
num_cells: [256, 256]
