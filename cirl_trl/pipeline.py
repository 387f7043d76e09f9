"""The whole CIRL pipeline as resumable stages: each stage is one recipe run in a process.

A stage writes into its own directory of the run directory and, once its recipe has
exited cleanly, ``stage.json`` there (command, commit, wall time). A rerun skips every
stage that has that file, so a stopped pipeline picks up where it stopped; the stage's
own recipe resumes from its checkpoints. A failing stage stops the pipeline with the
stage named and its log kept; the finished stages' outputs stay as they are.
"""

from __future__ import annotations

import datetime
import json
import shlex
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cirl_trl.benchmark.report import write_report
from cirl_trl.benchmark.tables import Results, ablation_tables, results_markdown
from cirl_trl.config import ABLATIONS
from cirl_trl.envs.town_schema import ForwardCameraSchema
from cirl_trl.files import atomic_write_text
from cirl_trl.reinforcement.curves import plot_learning_curves


class StageError(RuntimeError):
    """A stage's recipe failed: the stage, its exit code and its log."""


@dataclass(frozen=True)
class Stage:
    """One recipe run: ``recipes/<recipe>.py overrides... hydra.run.dir=<run_dir>/<directory>``."""

    name: str
    recipe: str
    directory: str
    overrides: Sequence[str] = field(default_factory=tuple)
    multirun: bool = False
    """A Hydra sweep (``-m``): its jobs go to ``<directory>/<hydra.sweep.subdir>``."""


def git_commit(cwd: str | Path | None = None) -> str:
    """The checked-out commit (with ``+dirty`` for uncommitted changes), or ``unknown``."""
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=cwd, check=True,
                             capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=cwd, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")


def shown_path(path: str | Path) -> Path:
    """``path`` relative to the working directory where it lies under it (commands in the
    report read the same on every machine), else absolute."""
    path = Path(path).resolve()
    return path.relative_to(Path.cwd()) if path.is_relative_to(Path.cwd()) else path


def run_stage(stage: Stage, run_dir: str | Path, recipes_dir: str | Path,
              echo: bool = True) -> dict[str, Any]:
    """Run ``stage`` unless its ``stage.json`` exists; returns that record.

    The recipe's output goes to ``<run_dir>/logs/<stage>.log`` (and the console).
    """
    run_dir = shown_path(run_dir)
    out = run_dir / stage.directory
    marker = out / "stage.json"
    if marker.is_file():
        return {**json.loads(marker.read_text()), "skipped": True}
    recipe = Path(recipes_dir) / f"{stage.recipe}.py"
    if stage.multirun:  # Hydra's -m goes before the overrides
        command = [sys.executable, str(recipe), "-m", *stage.overrides,
                   f"hydra.sweep.dir={out}"]
    else:
        command = [sys.executable, str(recipe), *stage.overrides, f"hydra.run.dir={out}"]
    logs = run_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    log_path = logs / f"{stage.name}.log"
    commit = git_commit(recipes_dir)  # the code the stage runs is the code at its start
    start = time.perf_counter()
    with open(log_path, "ab") as log:
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        assert process.stdout is not None
        for chunk in iter(lambda: process.stdout.read1(4096), b""):
            log.write(chunk)
            if echo:
                sys.stdout.buffer.write(chunk)
                sys.stdout.flush()
        code = process.wait()
    if code != 0:
        tail = log_path.read_text(errors="replace").strip().splitlines()[-5:]
        raise StageError(f"stage {stage.name!r} failed (exit code {code}); its log: {log_path}; "
                         f"last lines:\n  " + "\n  ".join(tail))
    record = {"stage": stage.name,
              "command": shlex.join(["python", f"recipes/{stage.recipe}.py", *command[2:]]),
              "commit": commit, "wall_s": round(time.perf_counter() - start, 1),
              "finished": datetime.datetime.now().isoformat(timespec="seconds")}
    atomic_write_text(marker, json.dumps(record, indent=2))
    return record


def run_stages(stages: Sequence[Stage], run_dir: Path, recipes_dir: str | Path, label: str
               ) -> list[dict[str, Any]]:
    """``run_stage`` on each of ``stages`` in order, saying which one runs; their records."""
    records = []
    for k, stage in enumerate(stages, 1):
        print(f"[{label} {k}/{len(stages)}] {stage.name} -> {run_dir / stage.directory}",
              flush=True)
        record = run_stage(stage, run_dir, recipes_dir)
        if record.get("skipped"):
            print(f"[{label}] {stage.name}: done before ({record['finished']}), skipped")
        records.append(record)
    return records


_FORWARD = ForwardCameraSchema()
FORWARD_ENV = ("env.base_env.config.camera.kind=forward",
               f"env.transforms.crop.height={_FORWARD.height_px}",
               f"env.transforms.crop.width={_FORWARD.width_px}")
"""Every stage's env on the forward camera: its whole frame (88 x 200) is the crop."""
FORWARD_ACTOR = (f"model.image_shape=[3,{_FORWARD.height_px},{_FORWARD.width_px}]",)
"""The actor stages' network takes that crop."""


def camera_overrides(camera: str) -> tuple[list[str], list[str]]:
    """The overrides that put a preset's stages on ``camera``: every stage's env's, and the
    actor stages' model's (none for the top-down camera, the recipes' default)."""
    if camera == "forward":
        return list(FORWARD_ENV), list(FORWARD_ACTOR)
    return [], []


def pipeline_stages(preset: Mapping[str, Any], run_dir: str | Path) -> list[Stage]:
    """Demonstrations, imitation, CIRL, the two RL baselines, MP's perception, then the
    scorings of the autopilot and the five methods, in the paper's Table 1 order, all on
    the preset's camera; only the stages of ``preset["methods"]``."""
    run_dir = shown_path(run_dir)
    methods = set(preset["methods"])
    demos = run_dir / "demos"
    il_checkpoint = run_dir / "train_il" / "checkpoints" / "best.pt"
    env, actor = camera_overrides(preset["camera"])
    learner = [*env, *actor, *preset["model"]]  # the stages that train an actor
    rl = [*learner, *preset["train_rl"], f"rl.demo_replay.data_path={demos}"]
    score = [*env, *preset["evaluate"]]
    every_policy = {"autopilot": "autopilot",
                    "mp": run_dir / "train_perception" / "checkpoints" / "perception.pt",
                    "il": il_checkpoint,
                    "rl_scratch": run_dir / "train_scratch" / "checkpoints" / "actor.pt",
                    "rl_a3c": run_dir / "train_a2c" / "checkpoints" / "actor.pt",
                    "cirl": run_dir / "train_cirl" / "checkpoints" / "actor.pt"}
    policies = {m: p for m, p in every_policy.items() if m in methods}
    trainings = [  # (stage, the methods that need it)
        (Stage("collect_demos", "collect_demos", "collect_demos",
               [f"data.path={demos}", *env, *preset["collect_demos"]]),
         {"il", "cirl", "rl_scratch"}),  # rl_scratch: its demo replay, where switched on
        (Stage("train_il", "train_il", "train_il",
               [f"data_path={demos}", *learner, *preset["train_il"]]), {"il", "cirl"}),
        (Stage("train_cirl", "train_rl", "train_cirl",
               ["init=il", f"il_checkpoint={il_checkpoint}", *rl]), {"cirl"}),
        (Stage("train_scratch", "train_rl", "train_scratch", ["init=scratch", *rl]),
         {"rl_scratch"}),
        (Stage("train_a2c", "train_a2c", "train_a2c", [*learner, *preset["train_a2c"]]),
         {"rl_a3c"}),
        (Stage("train_perception", "train_perception", "train_perception",
               [*env, *preset["train_perception"]]), {"mp"}),
    ]
    stages = [stage for stage, needed_by in trainings if needed_by & methods]
    stages += [Stage(f"score_{m}", "evaluate", f"score/{m}", [f"policy={p}", *score])
               for m, p in policies.items()]
    if preset.get("extras") and "cirl" in methods:
        stages.append(Stage("score_cirl_extras", "evaluate", "score/cirl_extras",
                            [f"policy={policies['cirl']}", *env, *preset["extras"]]))
    return stages + seed_stages(preset, run_dir, rl, every_policy, score)


def seed_stages(preset: Mapping[str, Any], run_dir: Path, rl: Sequence[str],
                policies: Mapping[str, str | Path], score: Sequence[str]) -> list[Stage]:
    """CIRL's RL stage again with each of ``preset["rl_seeds"]`` (from the same imitation
    checkpoint), then the probe for IL, CIRL and each seed (with ``score``, every scoring's
    overrides); none where the list is empty."""
    seeds = list(preset["rl_seeds"])
    if not seeds:
        return []
    il_checkpoint = policies["il"]
    trained = [Stage(f"train_cirl_seed{k}", "train_rl", f"train_cirl_seed{k}",
                     ["init=il", f"il_checkpoint={il_checkpoint}", *rl, f"rl.seed={k}"])
               for k in seeds]
    probed = {"il": il_checkpoint, "cirl": policies["cirl"],
              **{f"cirl_seed{k}": run_dir / f"train_cirl_seed{k}" / "checkpoints" / "actor.pt"
                 for k in seeds}}
    return trained + [Stage(f"probe_{name}", "evaluate", f"probe/{name}",
                            [f"policy={policy}", "scope=probe", *score])
                      for name, policy in probed.items()]


def merge_results(paths: Sequence[str | Path]) -> Results:
    """``results.json`` files merged: ``{method: {condition: {task: cell}}}``."""
    merged: dict[str, dict[str, Any]] = {}
    for path in paths:
        for method, by_condition in json.loads(Path(path).read_text()).items():
            merged.setdefault(method, {}).update(by_condition)
    return merged


def probe_cells(path: str | Path) -> dict[str, Any]:
    """``{condition: {task: cell}}`` of a scoring's ``results.json``, which holds one policy."""
    results = json.loads(Path(path).read_text())
    if len(results) != 1:
        raise ValueError(f"{path} holds {len(results)} policies ({', '.join(results)}); a "
                         f"probe scores one")
    return next(iter(results.values()))


CURVE_LABELS = {"train_cirl": "CIRL", "train_scratch": "RL from scratch (DDPG)",
                "train_a2c": "RL (A3C-style A2C)"}
"""The RL stages whose learning curves the report plots, and their labels."""


def run_pipeline(preset: Mapping[str, Any], run_dir: str | Path, recipes_dir: str | Path,
                 command: str) -> Path:
    """Every stage of ``preset`` (skipping finished ones), then ``report.md``."""
    run_dir = shown_path(run_dir)
    stages = pipeline_stages(preset, run_dir)
    records = run_stages(stages, run_dir, recipes_dir, "pipeline")
    score_dirs = [run_dir / s.directory for s in stages
                  if s.recipe == "evaluate" and s.name.startswith("score_")]
    probes = {s.name.removeprefix("probe_"): probe_cells(run_dir / s.directory / "results.json")
              for s in stages if s.name.startswith("probe_")}
    results = merge_results([d / "results.json" for d in score_dirs])
    atomic_write_text(run_dir / "results.json", json.dumps(results, indent=2))
    (run_dir / "results.md").write_text(results_markdown(results))
    ran = {s.name: run_dir / s.directory for s in stages}  # the preset's methods' stages
    rl_runs = {label: ran[name] for name, label in CURVE_LABELS.items() if name in ran}
    curves = plot_learning_curves(rl_runs, run_dir / "rl_curves.png") if rl_runs else None
    videos = sorted(p for d in score_dirs for p in (d / "videos").glob("*.gif"))
    perception = (json.loads((ran["train_perception"] / "iou.json").read_text())
                  if "train_perception" in ran else None)
    report = write_report(run_dir, preset, command, records, results,
                          curves.name if curves else None, videos,
                          perception, probes)
    print(f"[pipeline] written {report}")
    return report


def ablation_stages(names: Sequence[str], run_dir: str | Path, il_checkpoint: str | Path,
                    demos: str | Path, train_rl: Sequence[str], evaluate: Sequence[str],
                    conf_dir: str | Path) -> list[Stage]:
    """One Hydra sweep of ``train_rl.py -m +ablation=...``, then a scoring per ablation."""
    known = sorted(p.stem for p in (Path(conf_dir) / "ablation").glob("*.yaml"))
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ValueError(f"unknown ablation(s) {unknown or list(names)}; valid ablations: "
                         f"{', '.join(known)}")
    checkpoint = shown_path(il_checkpoint)
    if not checkpoint.is_file():
        raise FileNotFoundError(f"il_checkpoint {checkpoint} does not exist: train the "
                                f"imitation stage first (recipes/train_il.py)")
    sweep = Stage("sweep", "train_rl", "sweep", [
        f"+ablation={','.join(names)}", "init=il", f"il_checkpoint={checkpoint}",
        f"rl.demo_replay.data_path={shown_path(demos)}", *train_rl,
        "hydra.sweep.subdir=${hydra:runtime.choices.ablation}"], multirun=True)
    actors = shown_path(run_dir) / sweep.directory
    return [sweep, *(Stage(f"score_{n}", "evaluate", f"score/{n}",
                           [f"policy={actors / n / 'checkpoints' / 'actor.pt'}", *evaluate])
                     for n in names)]


def run_ablations(names: Sequence[str], run_dir: str | Path, recipes_dir: str | Path,
                  conf_dir: str | Path, il_checkpoint: str | Path, demos: str | Path,
                  train_rl: Sequence[str], evaluate: Sequence[str], command: str) -> Path:
    """The sweep, the scorings (skipping finished stages), then ``ablations.md``."""
    run_dir = shown_path(run_dir)
    stages = ablation_stages(names, run_dir, il_checkpoint, demos, train_rl, evaluate,
                             conf_dir)
    records = run_stages(stages, run_dir, recipes_dir, "ablations")
    results = {name: merge_results([run_dir / "score" / name / "results.json"])
               for name in names}
    atomic_write_text(run_dir / "results.json", json.dumps(results, indent=2))
    lines = ["# Ablations on TownBench (One turn)", "", f"- command: `{command}`",
             f"- commit: {', '.join(sorted({r['commit'] for r in records}))}",
             f"- RL overrides of every run: `{' '.join(train_rl) or '(the defaults)'}`", "",
             "| stage | wall time (s) | command |", "|---|---:|---|",
             *(f"| {r['stage']} | {r['wall_s']:.0f} | `{r['command']}` |" for r in records),
             "", ablation_tables(results)]
    out = run_dir / "ablations.md"
    out.write_text("\n".join(lines) + "\n")
    print(f"[ablations] written {out}")
    return out


__all__ = [
    "ABLATIONS",
    "Stage",
    "StageError",
    "ablation_stages",
    "camera_overrides",
    "git_commit",
    "merge_results",
    "pipeline_stages",
    "probe_cells",
    "run_ablations",
    "run_pipeline",
    "run_stage",
    "run_stages",
    "seed_stages",
]
