"""``python docs/results/default_1218/assemble.py``: docs/results/default_1218 for the world of
2026-12-18 (town2's plan and look, the traffic fix), built from the previous default run
(docs/results/default_world1) and today's stages under runs/pipeline/default."""
import json
import shutil
from pathlib import Path

from cirl_trl.benchmark.report import write_report
from cirl_trl.benchmark.tables import results_markdown
from cirl_trl.config import PresetSchema
from cirl_trl.files import atomic_write_text
from cirl_trl.reinforcement.curves import plot_learning_curves
from cirl_trl.schema import defaults

OLD = Path("docs/results/default_world1")
OUT = Path("docs/results/default_1218")
RUN = Path("runs/pipeline/default")
WORLD = Path("runs/world")
UNCHANGED = [("training", t) for t in ("straight", "one_turn", "navigation")] + [
    ("new_weather", t) for t in ("straight", "one_turn", "navigation")]


def cells(path: Path) -> dict:
    results = json.loads(path.read_text())
    assert len(results) == 1, path
    return next(iter(results.values()))


old = json.loads((OLD / "results.json").read_text())
rescored = {
    "autopilot": [WORLD / "autopilot_town1_nd_fix", WORLD / "autopilot_town2"],
    "mp": [RUN / "rescore/mp_town1_nd", RUN / "rescore/mp_town2"],
    "il": [RUN / "rescore/il_town1_nd", RUN / "rescore/il_town2"],
    "cirl": [RUN / "rescore/cirl_town1_nd", RUN / "rescore/cirl_town2"],
}
results: dict = {}
for method in ("autopilot", "mp", "il", "rl_scratch", "rl_a3c", "cirl"):
    if method in rescored:  # the same policy: its cells where the world did not change kept
        by_condition = {c: {} for c in ("training", "new_town", "new_weather",
                                        "new_town_weather")}
        for condition, task in UNCHANGED:
            by_condition[condition][task] = old[method][condition][task]
        for d in rescored[method]:
            for condition, tasks in cells(d / "results.json").items():
                by_condition[condition].update(tasks)
        results[method] = {c: {t: by_condition[c][t] for t in
                               ("straight", "one_turn", "navigation", "navigation_dynamic")}
                           for c in by_condition}
    else:  # retrained today: scored whole
        results[method] = cells(RUN / "score" / method / "results.json")

OUT.mkdir(parents=True, exist_ok=True)
atomic_write_text(OUT / "results.json", json.dumps(results, indent=2))
(OUT / "results.md").write_text(results_markdown(results))

old_stages = {s["stage"]: s for s in json.loads((OLD / "stages.json").read_text())}


def record(path: Path, note: str) -> dict:
    stage = json.loads(path.read_text())
    if stage["commit"].endswith("+dirty"):  # the edits beside these runs were docs only
        note += "; +dirty: uncommitted edits to the documentation only"
    return {**stage, "note": note}


today = "rescored today in the changed world"


kept = "kept from the previous default run (docs/results/default_world1)"
same_cells = ("its Straight, One turn and Navigation cells in town1 (training, new weather), "
              "where the world did not change; ")
stages = [
    {**old_stages["collect_demos"], "note": kept + ": " + old_stages["collect_demos"]["note"]},
    {**old_stages["train_il"], "note": kept + ": " + old_stages["train_il"]["note"]},
    {**old_stages["train_cirl"], "note": kept + ": " + old_stages["train_cirl"]["note"]},
    record(RUN / "train_scratch/stage.json",
           "run today through the pipeline's stage and run_stage, beside development work"),
    record(RUN / "train_a2c/stage.json",
           "run today through the pipeline's stage and run_stage, beside development work"),
    {**old_stages["train_perception"],
     "note": kept + " (the shipped policy=mp since 2026-12-18): " +
     old_stages["train_perception"]["note"]},
    json.loads((RUN / "rescore/perception_iou/stage.json").read_text()),
]
for method in ("autopilot", "mp", "il"):
    stages.append({**old_stages[f"score_{method}"],
                   "note": kept + " for " + same_cells + old_stages[f"score_{method}"]["note"]})
    stages += [record(d / "stage.json", today) for d in rescored[method]]
for method in ("rl_scratch", "rl_a3c"):
    stages.append(record(RUN / "score" / method / "stage.json",
                         "5 of the 25 pose pairs per task (20 or 10 episodes a cell), for time; "
                         "run today through the pipeline's stage and run_stage"))
stages.append({**old_stages["score_cirl"],
               "note": kept + " for " + same_cells + old_stages["score_cirl"]["note"]})
stages += [record(d / "stage.json", today) for d in rescored["cirl"]]
atomic_write_text(OUT / "stages.json", json.dumps(stages, indent=2))

iou = json.loads((RUN / "rescore/perception_iou/iou.json").read_text())
shutil.copyfile(RUN / "rescore/perception_iou/iou.json", OUT / "perception_iou.json")
shutil.copyfile(RUN / "rescore/perception_iou/iou.md", OUT / "perception_iou.md")
curves = plot_learning_curves({"RL from scratch (DDPG)": RUN / "train_scratch",
                               "RL (A3C-style A2C)": RUN / "train_a2c"}, OUT / "rl_curves.png")
videos = []
for method, source in {"autopilot": None, "mp": RUN / "rescore/mp_town2",
                       "il": RUN / "rescore/il_town2", "cirl": RUN / "rescore/cirl_town2",
                       "rl_scratch": RUN / "score/rl_scratch",
                       "rl_a3c": RUN / "score/rl_a3c"}.items():
    if source is None:
        continue
    gifs = sorted((source / "videos").glob("*new_town_navigation_dynamic*.gif")) or sorted(
        (source / "videos").glob("*navigation_dynamic*.gif"))
    if gifs:
        target = OUT / "score" / method / "videos" / gifs[0].name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(gifs[0], target)
        videos.append(target)
preset = {**defaults(PresetSchema), "note": (
    "The world of 2026-12-18: town2 with its own plan and look, and the traffic's junction "
    "fix. Stages kept from the previous default run where the world they saw did not "
    "change; every cell the change touched rescored (docs/results/default_1218/README.md).")}
write_report(OUT, preset, "python recipes/pipeline.py preset=default "
             "hydra.run.dir=runs/pipeline/default", stages, results, curves.name, videos, iou)
print("written", OUT)
