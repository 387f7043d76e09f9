"""Test-wide settings."""

import torch

# The suite runs in two processes, one per core (pytest -n 2); a second torch thread in each
# would only fight the other process for the cores (the RL recipes' learner uses one too).
torch.set_num_threads(1)
