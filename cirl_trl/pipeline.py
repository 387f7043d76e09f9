"""The whole CIRL pipeline as resumable stages: each stage is one recipe run in a process.

A stage writes into its own directory of the run directory and, once its recipe has
exited cleanly, ``stage.json`` there (command, commit, wall time). A rerun skips every
stage that has that file, so a stopped pipeline picks up where it stopped; the stage's
own recipe resumes from its checkpoints. A failing stage stops the pipeline with the
stage named and its log kept; the finished stages' outputs stay as they are.

Stages start in their list order, up to ``jobs`` at once, each once the stages it
``needs`` have finished: the RL stages and the scorings are single-threaded processes
(one learner thread; env workers that wait while it updates), so two of them share the
2 cores with little loss, while a multi-threaded training stage (``alone``) runs by itself.
"""

from __future__ import annotations

import datetime
import json
import os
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
    needs: Sequence[str] = field(default_factory=tuple)
    """The stages whose outputs it reads: it starts once they have finished."""
    alone: bool = False
    """Its torch threads take every core: nothing runs beside it (OpenMP threads that share
    their cores with another process lose most of their time waiting at barriers)."""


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


def _finished_record(stage: Stage, run_dir: Path) -> dict[str, Any] | None:
    marker = run_dir / stage.directory / "stage.json"
    return {**json.loads(marker.read_text()), "skipped": True} if marker.is_file() else None


class _StageRun:
    """A stage's recipe running in its own process, its output going to its log (and, with
    ``echo``, to the console as well, read by ``wait``)."""

    def __init__(self, stage: Stage, run_dir: Path, recipes_dir: str | Path, echo: bool):
        self.stage, self.echo = stage, echo
        self.out = run_dir / stage.directory
        recipe = Path(recipes_dir) / f"{stage.recipe}.py"
        if stage.multirun:  # Hydra's -m goes before the overrides
            self.command = [sys.executable, str(recipe), "-m", *stage.overrides,
                            f"hydra.sweep.dir={self.out}"]
        else:
            self.command = [sys.executable, str(recipe), *stage.overrides,
                            f"hydra.run.dir={self.out}"]
        logs = run_dir / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        self.log_path = logs / f"{stage.name}.log"
        self.commit = git_commit(recipes_dir)  # the code the stage runs is the code at its start
        self.log = open(self.log_path, "ab")  # noqa: SIM115  closed when the process ends
        self.start = time.perf_counter()
        self.process = subprocess.Popen(self.command, stderr=subprocess.STDOUT,
                                        stdout=subprocess.PIPE if echo else self.log)

    def poll(self) -> dict[str, Any] | None:
        """The stage's record once its process has exited (``StageError`` if it failed),
        else None."""
        pid, status, usage = os.wait4(self.process.pid, os.WNOHANG)
        return None if pid == 0 else self._end(status, usage)

    def wait(self) -> dict[str, Any]:
        """Wait for the process to exit; its record (``StageError`` if it failed)."""
        if self.echo:
            assert self.process.stdout is not None
            for chunk in iter(lambda: self.process.stdout.read1(4096), b""):
                self.log.write(chunk)
                sys.stdout.buffer.write(chunk)
                sys.stdout.flush()
        _, status, usage = os.wait4(self.process.pid, 0)
        return self._end(status, usage)

    def _end(self, status: int, usage: os.struct_rusage) -> dict[str, Any]:
        wall_s = time.perf_counter() - self.start
        self.process.returncode = code = os.waitstatus_to_exitcode(status)
        self.log.close()
        if code != 0:
            tail = self.log_path.read_text(errors="replace").strip().splitlines()[-5:]
            raise StageError(f"stage {self.stage.name!r} failed (exit code {code}); its log: "
                             f"{self.log_path}; last lines:\n  " + "\n  ".join(tail))
        record = {"stage": self.stage.name,
                  "command": shlex.join(["python", f"recipes/{self.stage.recipe}.py",
                                         *self.command[2:]]),
                  "commit": self.commit, "wall_s": round(wall_s, 1),
                  # the process and the workers it waited for: cpu_s / wall_s cores busy
                  "cpu_s": round(usage.ru_utime + usage.ru_stime, 1),
                  "finished": datetime.datetime.now().isoformat(timespec="seconds")}
        self.out.mkdir(parents=True, exist_ok=True)  # where the recipe wrote nothing there
        atomic_write_text(self.out / "stage.json", json.dumps(record, indent=2))
        return record


def run_stage(stage: Stage, run_dir: str | Path, recipes_dir: str | Path,
              echo: bool = True) -> dict[str, Any]:
    """Run ``stage`` unless its ``stage.json`` exists; returns that record.

    The recipe's output goes to ``<run_dir>/logs/<stage>.log`` (and the console).
    """
    run_dir = shown_path(run_dir)
    return _finished_record(stage, run_dir) or _StageRun(stage, run_dir, recipes_dir,
                                                         echo).wait()


def _check_order(stages: Sequence[Stage]) -> None:
    names = [s.name for s in stages]
    for k, stage in enumerate(stages):
        late = [n for n in stage.needs if n not in names[:k]]
        if late:
            raise ValueError(f"stage {stage.name!r} needs {late}, which must come before it "
                             f"in the list ({', '.join(names)})")


def run_stages(stages: Sequence[Stage], run_dir: Path, recipes_dir: str | Path, label: str,
               jobs: int = 1) -> list[dict[str, Any]]:
    """``run_stage`` on each of ``stages``, saying which one runs; their records.

    ``jobs=1``: one after another, each one's output on the console. More: stages start in
    their list order, up to ``jobs`` at once, each once its ``needs`` have finished, an
    ``alone`` stage with nothing beside it; their output goes to their logs. After a failed
    stage no other starts; those running finish, then its ``StageError`` is raised.
    """
    if jobs < 1:
        raise ValueError(f"jobs={jobs}: the stages run at once must be >= 1")
    _check_order(stages)
    run_dir = shown_path(run_dir)
    records: dict[str, dict[str, Any]] = {}
    running: list[_StageRun] = []
    pending = list(enumerate(stages, 1))
    failure: StageError | None = None
    while pending or running:
        while pending and failure is None:
            k, stage = pending[0]
            done = _finished_record(stage, run_dir)
            if done:
                print(f"[{label}] {stage.name}: done before ({done['finished']}), skipped",
                      flush=True)
                records[stage.name] = done
                pending.pop(0)
                continue
            if (any(n not in records for n in stage.needs) or len(running) >= jobs
                    or (running and (stage.alone or any(r.stage.alone for r in running)))):
                break
            print(f"[{label} {k}/{len(stages)}] {stage.name} -> {run_dir / stage.directory}"
                  + ("" if jobs == 1 else f" (log: {run_dir / 'logs' / stage.name}.log)"),
                  flush=True)
            running.append(_StageRun(stage, run_dir, recipes_dir, echo=jobs == 1))
            pending.pop(0)
        if not running:
            break
        ended = []
        while not ended:
            for run in running:
                try:
                    record = run.wait() if jobs == 1 else run.poll()
                except StageError as err:
                    print(f"[{label}] {run.stage.name}: failed", flush=True)
                    failure, record = failure or err, {}
                if record is not None:
                    ended.append(run)
                    if record:
                        records[run.stage.name] = record
                        if jobs > 1:
                            print(f"[{label}] {run.stage.name}: finished in "
                                  f"{record['wall_s']:.0f} s", flush=True)
            if not ended:
                time.sleep(0.5)
        running = [r for r in running if r not in ended]
    if failure is not None:
        raise failure
    return [records[s.name] for s in stages]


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
    """Demonstrations, imitation, CIRL and its seeds, the two RL baselines, MP's perception,
    the scorings of the autopilot and the five methods (in the paper's Table 1 order), the
    probes, all on the preset's camera; only the stages of ``preset["methods"]``.

    The list is the order the stages start in (``run_stages``): the imitation stage by
    itself, then the RL stages two at a time, the autopilot's scoring beside the last of
    them, MP's perception by itself, then the A2C stage beside the first scorings.
    """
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
    trainer = {"mp": "train_perception", "il": "train_il", "rl_scratch": "train_scratch",
               "rl_a3c": "train_a2c", "cirl": "train_cirl"}
    scores = {m: Stage(f"score_{m}", "evaluate", f"score/{m}", [f"policy={p}", *score],
                       needs=(trainer[m],) if m in trainer else ())
              for m, p in every_policy.items()}
    stages = [  # (stage, the methods that need it), in the order they start
        (Stage("collect_demos", "collect_demos", "collect_demos",
               [f"data.path={demos}", *env, *preset["collect_demos"]]),
         {"il", "cirl", "rl_scratch"}),  # rl_scratch: its demo replay, where switched on
        (Stage("train_il", "train_il", "train_il",
               [f"data_path={demos}", *learner, *preset["train_il"]],
               needs=("collect_demos",), alone=True), {"il", "cirl"}),
        (Stage("train_cirl", "train_rl", "train_cirl",
               ["init=il", f"il_checkpoint={il_checkpoint}", *rl],
               needs=("collect_demos", "train_il")), {"cirl"}),
        (Stage("train_scratch", "train_rl", "train_scratch",
               ["init=scratch", *rl, *preset["train_scratch"]], needs=("collect_demos",)),
         {"rl_scratch"}),
        *((s, {"cirl"}) for s in seed_trainings(preset, rl, il_checkpoint)),
        (scores["autopilot"], {"autopilot"}),
        (Stage("train_perception", "train_perception", "train_perception",
               [*env, *preset["train_perception"]], alone=True), {"mp"}),
        (Stage("train_a2c", "train_a2c", "train_a2c", [*learner, *preset["train_a2c"]]),
         {"rl_a3c"}),
        *((scores[m], {m}) for m in every_policy if m != "autopilot"),
    ]
    stages = [stage for stage, needed_by in stages if needed_by & methods]
    if preset.get("extras") and "cirl" in methods:
        stages.append(Stage("score_cirl_extras", "evaluate", "score/cirl_extras",
                            [f"policy={every_policy['cirl']}", *env, *preset["extras"]],
                            needs=("train_cirl",)))
    return stages + seed_probes(preset, run_dir, every_policy, score)


def seed_trainings(preset: Mapping[str, Any], rl: Sequence[str], il_checkpoint: str | Path
                   ) -> list[Stage]:
    """CIRL's RL stage again (``rl``, its overrides) with each of ``preset["rl_seeds"]``, from
    the same imitation checkpoint; none where the list is empty."""
    return [Stage(f"train_cirl_seed{k}", "train_rl", f"train_cirl_seed{k}",
                  ["init=il", f"il_checkpoint={il_checkpoint}", *rl, f"rl.seed={k}"],
                  needs=("collect_demos", "train_il"))
            for k in preset["rl_seeds"]]


def seed_probes(preset: Mapping[str, Any], run_dir: Path, policies: Mapping[str, str | Path],
                score: Sequence[str]) -> list[Stage]:
    """The probe for IL, CIRL and each of ``preset["rl_seeds"]`` (with ``score``, every
    scoring's overrides); none where the list is empty."""
    seeds = list(preset["rl_seeds"])
    if not seeds:
        return []
    probed = {"il": (policies["il"], "train_il"), "cirl": (policies["cirl"], "train_cirl"),
              **{f"cirl_seed{k}": (run_dir / f"train_cirl_seed{k}" / "checkpoints" / "actor.pt",
                                   f"train_cirl_seed{k}") for k in seeds}}
    return [Stage(f"probe_{name}", "evaluate", f"probe/{name}",
                  [f"policy={policy}", "scope=probe", *score], needs=(trainer,))
            for name, (policy, trainer) in probed.items()]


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
    records = run_stages(stages, run_dir, recipes_dir, "pipeline", preset["jobs"])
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
    "seed_probes",
    "seed_trainings",
]
