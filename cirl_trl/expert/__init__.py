"""The privileged autopilot that drives TownBench routes from the true state of the world."""

from cirl_trl.expert.autopilot import Autopilot

__all__ = ["Autopilot"]
