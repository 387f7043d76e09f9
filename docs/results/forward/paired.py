"""Episode-by-episode comparison of scorings of the same suite, from their journals.

    python docs/results/forward/paired.py FIRST_JOURNAL JOURNAL [JOURNAL ...]
    cd docs/results/forward && python paired.py journals/il.jsonl.gz journals/cirl_seed*.gz

Each journal is a scoring's ``episodes.jsonl`` (``recipes/evaluate.py`` writes it in its
run directory), or it gzipped (``journals/`` here holds this table's); all must have scored
the same episodes (the same suite, pose pairs and seed). For each later journal against
the first: the episodes that only it succeeds in and those that only the first one does,
by task and condition, and a two-sided sign test on them (exact binomial, p = 0.5).
"""

from __future__ import annotations

import gzip
import json
import math
import sys
from collections import Counter
from pathlib import Path

from cirl_trl.benchmark.suite import suite_episodes
from cirl_trl.envs.conditions import CONDITIONS
from cirl_trl.envs.pose_pairs import POSES_PER_TASK
from cirl_trl.envs.tasks import TASK_NAMES


def successes(journal: Path) -> tuple[str, list[bool]]:
    """The journal's episodes signature and each episode's success, in suite order."""
    text = (gzip.decompress(journal.read_bytes()).decode() if journal.suffix == ".gz"
            else journal.read_text())
    lines = text.splitlines()
    signature = json.loads(lines[0])["signature"]["episodes"]
    found: dict[int, bool] = {}
    for line in lines[1:]:
        batch = json.loads(line)
        for k, result in enumerate(batch["results"]):
            found[batch["start"] + k] = bool(result["success"])
    if sorted(found) != list(range(len(found))):
        raise SystemExit(f"{journal}: episodes missing (an unfinished scoring?)")
    return signature, [found[k] for k in range(len(found))]


def sign_test_p(wins: int, losses: int) -> float:
    """Two-sided exact sign test of ``wins`` against ``losses`` (ties left out)."""
    n, k = wins + losses, min(wins, losses)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)


def main(paths: list[str]) -> None:
    if len(paths) < 2:
        raise SystemExit(__doc__)
    (base_signature, base), *others = [successes(Path(p)) for p in paths]
    # the whole suite on its first ``poses`` pose pairs a cell
    suites = {len(e): e for e in (suite_episodes(list(CONDITIONS), list(TASK_NAMES), p)
                                  for p in range(1, POSES_PER_TASK + 1))}
    if len(base) not in suites:
        raise SystemExit(f"{paths[0]}: {len(base)} episodes, not the whole suite on some "
                         f"number of pose pairs")
    episodes = suites[len(base)]
    for path, (signature, runs) in zip(paths[1:], others, strict=True):
        if signature != base_signature:
            raise SystemExit(f"{path} scored other episodes than {paths[0]}")
        only = {"later": Counter(), "first": Counter()}
        for (condition, task, _), a, b in zip(episodes, base, runs, strict=True):
            if a != b:
                only["later" if b else "first"][(condition, task)] += 1
        wins, losses = sum(only["later"].values()), sum(only["first"].values())
        print(f"\n{path} against {paths[0]}: successes {sum(runs)} against {sum(base)} of "
              f"{len(base)}; only it {wins}, only the first {losses}, sign test "
              f"p = {sign_test_p(wins, losses):.2g}")
        for task in TASK_NAMES:
            row = [f"{only['later'][(c, task)]}/{only['first'][(c, task)]}"
                   for c in CONDITIONS]
            print(f"  {task:20s} " + "  ".join(f"{c}: {r}" for c, r in
                                               zip(CONDITIONS, row, strict=True)))


if __name__ == "__main__":
    main(sys.argv[1:])
