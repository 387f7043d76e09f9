"""The networks of CIRL: the branched actor (controllable imitation network)."""

from cirl_trl.models.branched import BranchedActorNet, build_actor, make_actor

__all__ = ["BranchedActorNet", "build_actor", "make_actor"]
