"""cirl_trl: Controllable Imitative Reinforcement Learning (Liang et al., ECCV 2018) in TorchRL.

Importing it registers TownBench's ``cirl_trl/Town-v0`` with gymnasium, as importing
highway_env registers highway-env's envs.
"""

from cirl_trl import envs as _envs  # noqa: F401  registers cirl_trl/Town-v0

__version__ = "0.1.0"
