"""Stage 1 of CIRL: controllable imitation of the expert's demonstrations."""

from cirl_trl.imitation.checkpoint import (
    CheckpointError,
    describe_transform,
    load_actor,
    preprocess_transforms,
    read_checkpoint,
)
from cirl_trl.imitation.train import imitation_loss, train_imitation

__all__ = ["CheckpointError", "describe_transform", "imitation_loss", "load_actor",
           "preprocess_transforms", "read_checkpoint", "train_imitation"]
