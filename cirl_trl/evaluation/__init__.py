"""Closed-loop evaluation of a policy, below the stages that train one: episodes under
CoRL2017's rules, CARLA's infraction counting and episode videos. The RL stages' evaluator
and the benchmark both drive through it."""

from cirl_trl.evaluation.episodes import autopilot_policy, run_episodes

__all__ = ["autopilot_policy", "run_episodes"]
