"""Stage 1 of CIRL: controllable imitation of the expert's demonstrations."""

from cirl_trl.imitation.train import imitation_loss, train_imitation

__all__ = ["imitation_loss", "train_imitation"]
