"""The networks of CIRL: the branched actor (controllable imitation network)."""

from cirl_trl.models.branched import (
    ACTION_DIM,
    BranchedActorNet,
    CommandBranches,
    FeatureEncoder,
    build_actor,
    make_actor,
)

__all__ = ["ACTION_DIM", "BranchedActorNet", "CommandBranches", "FeatureEncoder", "build_actor",
           "make_actor"]
