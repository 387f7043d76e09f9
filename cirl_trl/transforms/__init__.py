"""TorchRL transforms that turn the town env's output into CIRL's inputs and reward.

They read only the envs; the RL stage's frozen encoder, which runs the actor's network, is
``reinforcement.encoder``."""

from cirl_trl.transforms.command import CommandOneHot
from cirl_trl.transforms.image import CropResize
from cirl_trl.transforms.reward import REWARD_TERMS, CIRLReward, cirl_reward_terms

__all__ = ["REWARD_TERMS", "CIRLReward", "CommandOneHot", "CropResize", "cirl_reward_terms"]
