"""Stage 2 of CIRL: imitative DDPG from the imitation actor, and the RL-from-scratch baseline;
and the paper's "RL (A3C)" baseline (A2C from scratch)."""

from cirl_trl.reinforcement.a2c import train_a2c
from cirl_trl.reinforcement.exploration import PAPER_OU_MU, PAPER_OU_SIGMA, ou_exploration
from cirl_trl.reinforcement.networks import DDPGNetworks, mlp_networks, town_networks
from cirl_trl.reinforcement.replay import DemoKeepingWriter, ProportionalSampler, demo_transitions
from cirl_trl.reinforcement.train import train_ddpg

__all__ = ["PAPER_OU_MU", "PAPER_OU_SIGMA", "DDPGNetworks", "DemoKeepingWriter",
           "ProportionalSampler", "demo_transitions", "mlp_networks", "ou_exploration",
           "town_networks", "train_a2c", "train_ddpg"]
