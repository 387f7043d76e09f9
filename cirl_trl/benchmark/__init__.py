"""The CoRL2017 benchmark on TownBench: closed-loop episodes, success rates and tables."""

from cirl_trl.benchmark.episodes import autopilot_policy, run_episodes
from cirl_trl.benchmark.suite import ALL_CONDITIONS, CONDITIONS, EXTRA_CONDITIONS, evaluate
from cirl_trl.benchmark.tables import results_markdown

__all__ = ["ALL_CONDITIONS", "CONDITIONS", "EXTRA_CONDITIONS", "autopilot_policy", "evaluate",
           "results_markdown", "run_episodes"]
