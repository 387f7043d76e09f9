"""Stage 1 of CIRL: controllable imitation of the expert's demonstrations."""

from cirl_trl.imitation.checkpoint import CheckpointError, load_actor, read_checkpoint
from cirl_trl.imitation.train import imitation_loss, train_imitation

__all__ = ["CheckpointError", "imitation_loss", "load_actor", "read_checkpoint",
           "train_imitation"]
