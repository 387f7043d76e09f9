"""The pipeline's report: TownBench's tables beside the paper's, bar charts, learning curves.

Every statement about the paper's ordering is computed from the results it prints.
"""

from __future__ import annotations

import datetime
import os
import platform
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt

from cirl_trl.benchmark.paper import TABLE1, TASK_TITLES
from cirl_trl.benchmark.tables import (
    COMPLETION_NOTE,
    TABLE3_CONDITIONS,
    TABLE4_CONDITIONS,
    Results,
    completion_table,
    method_title,
    paper_table1,
    paper_table3,
    paper_table4,
    perception_table,
    seeds_table,
    table1,
    table3,
    table4,
)
from cirl_trl.envs.conditions import CONDITIONS


def plot_success_bars(results: Results, out: str | Path) -> Path:
    """One panel per CoRL2017 condition: success % per task, a bar per method, and the
    paper's CIRL and IL as markers."""
    conditions = [c for c in CONDITIONS if any(c in r for r in results.values())]
    if not conditions:
        raise ValueError("no CoRL2017 condition in the results: nothing to plot")
    fig, axes = plt.subplots(1, len(conditions), figsize=(4.2 * len(conditions), 3.6),
                             squeeze=False, sharey=True)
    methods = list(results)
    width = 0.8 / len(methods)
    for ax, condition in zip(axes[0], conditions, strict=True):
        tasks = [t for t in TASK_TITLES if any(t in r.get(condition, {}) for r in results.values())]
        for k, method in enumerate(methods):
            cells = results[method].get(condition, {})
            xs = [i + (k - (len(methods) - 1) / 2) * width for i in range(len(tasks))]
            ax.bar(xs, [100 * cells[t]["success_rate"] if t in cells else 0 for t in tasks],
                   width, label=method_title(method))
        for paper_method, marker in (("cirl", "*"), ("il", "o")):
            ax.scatter(range(len(tasks)), [TABLE1[paper_method][condition][t] for t in tasks],
                       marker=marker, color="black", zorder=3, s=30,
                       label=f"paper {method_title(paper_method)}")
        ax.set_xticks(range(len(tasks)), [TASK_TITLES[t] for t in tasks], rotation=20)
        ax.set_title(CONDITIONS[condition].title)
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("success (%)")
    axes[0][-1].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _mean_rate(results: Results, method: str, condition: str) -> float | None:
    cells = results.get(method, {}).get(condition, {})
    return (sum(c["success_rate"] for c in cells.values()) / len(cells)) if cells else None


def ordering_findings(results: Results) -> list[str]:
    """The paper's claims checked on these results: CIRL above IL above RL in each cell,
    and the learned policies' drop from the training town to the new town."""
    findings = []
    pairs = [("cirl", "il"), ("il", "rl_scratch"), ("cirl", "rl_scratch"), ("cirl", "mp"),
             ("cirl", "rl_a3c"), ("il", "rl_a3c"), ("il", "mp")]
    for better, worse in pairs:
        if better not in results or worse not in results:
            continue
        cells = [(c, t) for c in CONDITIONS for t in TASK_TITLES
                 if t in results[better].get(c, {}) and t in results[worse].get(c, {})]
        if not cells:
            continue
        above = sum(results[better][c][t]["success_rate"] > results[worse][c][t]["success_rate"]
                    for c, t in cells)
        ties = sum(results[better][c][t]["success_rate"] == results[worse][c][t]["success_rate"]
                   for c, t in cells)
        paper_worse = "rl_a3c" if worse == "rl_scratch" else worse
        paper_above = sum(TABLE1[better][c][t] > TABLE1[paper_worse][c][t] for c, t in cells)
        findings.append(
            f"{method_title(better)} above {method_title(worse)}: in {above} of {len(cells)} "
            f"cells ({ties} ties); the paper: {better.upper()} above "
            f"{method_title(paper_worse)} in {paper_above} of {len(cells)}.")
    for method in ("mp", "il", "cirl"):
        train, new = (_mean_rate(results, method, c) for c in ("training", "new_town"))
        if train is None or new is None:
            continue
        paper_train, paper_new = (sum(TABLE1[method][c].values()) / 4
                                  for c in ("training", "new_town"))
        verdict = "drops" if new < train else "does not drop"
        findings.append(
            f"{method_title(method)} {verdict} in the new town: mean success {100 * train:.0f} % "
            f"in training conditions, {100 * new:.0f} % in the new town (the paper: "
            f"{paper_train:.0f} % -> {paper_new:.0f} %).")
    return findings


def _finished_at(stage: Mapping[str, Any]) -> datetime.datetime:
    return datetime.datetime.fromisoformat(stage["finished"])


def _duration(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    return f"{minutes} min {secs:02d} s" if minutes else f"{secs} s"


def write_report(run_dir: str | Path, preset: Mapping[str, Any], command: str,
                 stages: Sequence[Mapping[str, Any]], results: Results,
                 curves: str | None = None, videos: Sequence[Path] = (),
                 perception: Mapping[str, Mapping[str, Any]] | None = None,
                 probes: Mapping[str, Results] | None = None) -> Path:
    """``report.md`` in ``run_dir``: how it was made, the tables, the plots, the videos;
    ``perception``: MP's ``iou.json``, shown beside its success rates; ``probes``: the probe's
    ``{condition: {task: cell}}`` per policy (``il``, ``cirl``, ``cirl_seed<k>``)."""
    run_dir = Path(run_dir)
    bars = plot_success_bars(results, run_dir / "success_bars.png")
    total_s = sum(s["wall_s"] for s in stages)
    starts = [_finished_at(s) - datetime.timedelta(seconds=s["wall_s"]) for s in stages]
    span_s = (max(map(_finished_at, stages)) - min(starts)).total_seconds() if stages else 0.0
    lines = [f"# TownBench results: preset `{preset['name']}`", ""]
    if preset.get("note"):
        lines += [f"> **{preset['note']}**", ""]
    lines += [
        f"- command: `{command}`",
        f"- camera: {preset['camera']}",
        f"- machine: {platform.machine()}, {os.cpu_count()} CPU cores, "
        f"{platform.system()} {platform.release()}, Python {platform.python_version()}",
        f"- wall time, the first stage's start to the last one's end: {_duration(span_s)} "
        f"(a resumed run's pauses included); the stages' own times add up to "
        f"{_duration(total_s)}, up to {preset.get('jobs', 1)} running at once", "",
        "| stage | wall time | finished | commit | command |", "|---|---:|---|---|---|",
        *(f"| {s['stage']} | {_duration(s['wall_s'])} | {s['finished']} | {s['commit']} | "
          f"`{s['command']}`{' (' + s['note'] + ')' if s.get('note') else ''} |"
          for s in stages),
        "", "## Success rate (%), CoRL2017 conditions", "",
        "TownBench, this run:", "", table1(results), "",
        "The paper's Table 1 (its RL row is A3C trained for 10M steps; TownBench's "
        "`rl_a3c` is an A2C at the budget in the stage's command, `rl_scratch` DDPG from "
        "scratch at CIRL's budget):", "", paper_table1(), "",
        f"![success per condition]({bars.name})", "",
        "## Route completion / driving score (%), CoRL2017 conditions", "",
        COMPLETION_NOTE, "", completion_table(results), "",
        "## Against the paper's ordering", "", *(f"- {f}" for f in ordering_findings(results)),
    ]
    if perception:
        lines += ["", "## MP: perception quality beside success", "",
                  "Mean IoU of the segmentation net on held-out frames of each condition (it "
                  "is trained in the training town under the training weathers):", "",
                  perception_table(perception, results)]
    if any(c in r for r in results.values() for c in TABLE3_CONDITIONS):
        lines += ["", "## New paths and New weather2 (the paper's Table 3)", "", table3(results),
                  "", "The paper:", "", paper_table3()]
    if any(c in r for r in results.values() for c in TABLE4_CONDITIONS):
        lines += ["", "## Navigation per weather (the paper's Table 4)", "", table4(results),
                  "", "The paper:", "", paper_table4()]
    if probes:
        lines += ["", "## CIRL's RL stage over seeds: the probe", "",
                  "The RL stage run again from the same imitation checkpoint with other seeds, "
                  "each policy scored on the experiments' probe (`scope=probe`: the four tasks "
                  "in the training town and the new town, 6 pose pairs, 2 weathers; success "
                  "%):", "", seeds_table(probes)]
    if curves:
        lines += ["", "## Learning curves of the RL stages", "",
                  f"![learning curves]({curves})"]
    if videos:
        lines += ["", "## Videos (camera view | overview, with the command)", "",
                  *(f"- [{v.name}]({v.relative_to(run_dir)})" for v in videos)]
    lines += ["", "Infractions (km driven per infraction) and episodes per cell: "
              "[results.md](results.md); every number: [results.json](results.json).", ""]
    out = run_dir / "report.md"
    out.write_text("\n".join(lines))
    return out


__all__ = ["ordering_findings", "plot_success_bars", "write_report"]
