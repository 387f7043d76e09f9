"""The networks of CIRL: the branched actor (controllable imitation network), and the
rules CIL's agent drives its controls through. ``models.checkpoint`` rebuilds an actor and
its image preprocessing from a checkpoint file."""

from cirl_trl.models.branched import (
    ACTION_DIM,
    BranchedActorNet,
    CommandBranches,
    FeatureEncoder,
    build_actor,
    make_actor,
)
from cirl_trl.models.control import (
    CIL_RULES,
    CONTROLS,
    IMITATION_SPEED_HEAD,
    CILControl,
    method_control,
    with_control,
)

__all__ = [
    "ACTION_DIM",
    "CIL_RULES",
    "CONTROLS",
    "IMITATION_SPEED_HEAD",
    "BranchedActorNet",
    "CILControl",
    "CommandBranches",
    "FeatureEncoder",
    "build_actor",
    "make_actor",
    "method_control",
    "with_control",
]
