"""The CoRL2017 benchmark on TownBench: closed-loop episodes and success rates."""

from cirl_trl.benchmark.episodes import autopilot_policy, run_episodes
from cirl_trl.benchmark.suite import CONDITIONS, evaluate, results_table

__all__ = ["CONDITIONS", "autopilot_policy", "evaluate", "results_table", "run_episodes"]
