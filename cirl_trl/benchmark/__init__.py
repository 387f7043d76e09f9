"""The CoRL2017 benchmark on TownBench: the suite's success rates, its tables and report, and
the policies a scoring names (``policy=...``). It drives its episodes through ``evaluation``."""

from cirl_trl.benchmark.suite import evaluate
from cirl_trl.benchmark.tables import results_markdown

__all__ = ["evaluate", "results_markdown"]
