"""cirl_trl: Controllable Imitative Reinforcement Learning (Liang et al., ECCV 2018) in TorchRL."""

__version__ = "0.1.0"
