"""Learning curves of RL runs on one plot: CIRL against the RL-from-scratch baseline."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt


def read_history(run_dir: str | Path) -> tuple[str, list[dict]]:
    """(metric name, evaluation history) of the run in ``run_dir``, from its eval.json."""
    path = Path(run_dir) / "eval.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: is {run_dir} a finished "
                                f"recipes/train_rl.py run directory?")
    summary = json.loads(path.read_text())
    return summary["metric"], summary["history"]


def plot_learning_curves(runs: Mapping[str, str | Path], out: str | Path,
                         title: str = "TownBench training routes") -> Path:
    """One line per run (label -> run directory): the evaluation metric against env frames.

    Town runs also get their per-task success rates as thin lines.
    """
    if not runs:
        raise ValueError("give at least one run: runs={label: run_dir}")
    fig, ax = plt.subplots(figsize=(7, 4))
    metrics = set()
    for colour, (label, run_dir) in zip(plt.rcParams["axes.prop_cycle"].by_key()["color"],
                                        runs.items(), strict=False):
        metric, history = read_history(run_dir)
        metrics.add(metric)
        frames = [h["frames"] for h in history]
        ax.plot(frames, [h[f"eval/{metric}"] for h in history], "o-", color=colour, lw=2,
                label=label)
        prefix = f"eval/{metric}/"
        for key in sorted({k for h in history for k in h if k.startswith(prefix)}):
            ax.plot(frames, [h.get(key) for h in history], "--", color=colour, lw=0.8,
                    alpha=0.6, label=f"{label}: {key[len(prefix):]}")
    if len(metrics) > 1:
        raise ValueError(f"the runs report different metrics {sorted(metrics)}: plot towns "
                         f"and gym envs apart")
    metric = metrics.pop()
    ax.set_xlabel("env frames")
    ax.set_ylabel(metric.replace("_", " "))
    if metric == "success_rate":
        ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
