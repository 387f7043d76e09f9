"""The pipeline's stages, the ablation configs, the report, and the whole chain, tiny."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from _routes import SHORT_STRAIGHT
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from PIL import Image

from cirl_trl.benchmark.report import ordering_findings
from cirl_trl.benchmark.tables import ablation_tables
from cirl_trl.errors import ConfigError
from cirl_trl.evaluation.infractions import INFRACTION_KINDS
from cirl_trl.pipeline import (
    ABLATIONS,
    Stage,
    StageError,
    ablation_stages,
    run_stage,
    run_stages,
)

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
RECIPES = ROOT / "recipes"

EXPECTED_CHANGES = {
    "none": {},
    "steer_reward_off": {"env.transforms.reward.enabled.steer": False},
    "demo_replay": None,  # the sampler and the switch: checked below
    "more_steps": {"rl.frames_factor": pytest.approx(5 / 3)},
    "reward_x10": {"env.transforms.reward.scale": 10.0},
    "reward_div10": {"env.transforms.reward.scale": 0.1},
    "no_speed_reward": {"env.transforms.reward.enabled.speed": False},
    "no_offroad_collision_reward": {"env.transforms.reward.enabled.offroad": False,
                                    "env.transforms.reward.enabled.collision": False},
    "paper_settings": {"rl.exploration.mu": [0.0, 0.15, 0.5],
                       "rl.exploration.sigma": [0.02, 0.05, 0.0], "rl.anchor_weight": 0.0,
                       "rl.critic_warmup_frames": 0, "rl.actor_optimizer.lr": 1e-5,
                       "rl.total_frames": 300000, "rl.collect_during_updates": False,
                       "rl.workers": 2, "rl.envs_per_worker": 8,
                       "env.transforms.reward.turn_steer_dead_band": 0.0},
}


def _flat(node, prefix=""):
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            out.update(_flat(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: node}


def _composed(*overrides):
    import torchrl.trainers.algorithms.configs  # noqa: F401  torchrl's config nodes

    with initialize_config_dir(str(CONF), version_base="1.3"):
        cfg = compose("train_rl", overrides=list(overrides))
    return _flat(OmegaConf.to_container(cfg, resolve=False))


def test_every_ablation_has_a_config():
    assert sorted(ABLATIONS) == sorted(p.stem for p in (CONF / "ablation").glob("*.yaml"))


@pytest.mark.parametrize("name", ABLATIONS)
def test_an_ablation_changes_exactly_the_setting_it_names(name):
    base, changed = _composed(), _composed(f"+ablation={name}")
    diff = {k: changed.get(k) for k in set(base) | set(changed) if base.get(k) != changed.get(k)}
    if name == "demo_replay":
        assert diff.pop("rl.demo_replay.enabled") is True
        assert diff.pop("rl.replay_buffer.sampler._target_").endswith("ProportionalSampler")
        assert set(diff) <= {f"rl.replay_buffer.sampler.{k}"
                             for k in ("max_capacity", "alpha", "beta", "eps")}
    else:
        assert diff == EXPECTED_CHANGES[name]


def test_unknown_ablations_and_a_missing_checkpoint_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"valid ablations: .*steer_reward_off"):
        ablation_stages(["steer_reward_of"], tmp_path, tmp_path, tmp_path, [], [], CONF)
    with pytest.raises(FileNotFoundError, match=r"il_checkpoint .* does not exist"):
        ablation_stages(["none"], tmp_path, tmp_path / "best.pt", tmp_path, [], [], CONF)


@pytest.mark.slow
def test_an_unknown_preset_lists_the_valid_ones(tmp_path):
    result = subprocess.run([sys.executable, "recipes/pipeline.py", "preset=fast",
                             f"hydra.run.dir={tmp_path}"], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode != 0
    assert "preset" in result.stderr and all(p in result.stderr
                                             for p in ("quick", "default", "paper"))


@pytest.mark.slow
@pytest.mark.parametrize("stored", [None, {"kind": "cirl_trl/ddpg-state", "version": 1}])
def test_a_missing_or_foreign_policy_file_is_a_clear_error(tmp_path, stored):
    policy = tmp_path / "policy.pt"
    if stored is not None:
        torch.save(stored, policy)
    result = subprocess.run([sys.executable, "recipes/evaluate.py", f"policy={policy}",
                             f"hydra.run.dir={tmp_path / 'run'}"],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0 and "Traceback" not in result.stderr
    expected = "does not exist" if stored is None else "it holds 'cirl_trl/ddpg-state'"
    assert expected in result.stderr and "valid: autopilot" in result.stderr


@pytest.mark.slow
def test_a_failed_stage_is_named_and_the_finished_ones_stay(tmp_path):
    tiny = ["conditions=[training]", "tasks=[straight]", "poses=1", "weathers=[ClearNoon]",
            "workers=1", "videos.per_condition=0"]
    first = Stage("score_autopilot", "evaluate", "score/autopilot", ["policy=autopilot", *tiny])
    record = run_stage(first, tmp_path, RECIPES, echo=False)
    results = tmp_path / "score" / "autopilot" / "results.json"
    before = results.read_bytes()
    assert record["wall_s"] > 0 and "recipes/evaluate.py" in record["command"]
    broken = Stage("score_il", "evaluate", "score/il", [f"policy={tmp_path / 'none.pt'}", *tiny])
    with pytest.raises(StageError, match=r"(?s)stage 'score_il' failed .*does not exist"):
        run_stage(broken, tmp_path, RECIPES, echo=False)
    assert not (tmp_path / "score" / "il" / "stage.json").exists()
    assert results.read_bytes() == before
    again = run_stage(first, tmp_path, RECIPES, echo=False)
    assert again["skipped"] and again["wall_s"] == record["wall_s"]


_TIMED_RECIPE = """
import multiprocessing, pathlib, sys, time

def burn(seconds):  # CPU time in a worker process, as the recipes' env workers spend it
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass

if __name__ == "__main__":
    args = dict(a.split("=", 1) for a in sys.argv[1:])
    timeline = pathlib.Path(args["timeline"])
    with timeline.open("a") as f:
        f.write(f"{args['name']} start {time.time()}\\n")
    if "burn_s" in args:
        worker = multiprocessing.get_context("spawn").Process(target=burn,
                                                             args=(float(args["burn_s"]),))
        worker.start()
        worker.join()
    time.sleep(float(args.get("sleep_s", 0.3)))
    with timeline.open("a") as f:
        f.write(f"{args['name']} end {time.time()}\\n")
    sys.exit(int(args.get("code", 0)))
"""


def _timed_stages(tmp_path, specs):
    """Stages of a recipe that notes when it starts and ends: ``(name, needs, alone,
    extra args)`` each; the recipe directory."""
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    (recipes / "timed.py").write_text(_TIMED_RECIPE)
    timeline = tmp_path / "timeline.txt"
    return recipes, timeline, [
        Stage(name, "timed", name, [f"name={name}", f"timeline={timeline}", *extra],
              needs=needs, alone=alone) for name, needs, alone, extra in specs]


def _spans(timeline):
    times = {}
    for line in timeline.read_text().splitlines():
        name, edge, t = line.split()
        times.setdefault(name, {})[edge] = float(t)
    return {name: (t["start"], t.get("end")) for name, t in times.items()}


def test_stages_run_two_at_a_time_after_what_they_need_and_alone_where_marked(tmp_path):
    recipes, timeline, stages = _timed_stages(tmp_path, [
        ("demos", (), False, ["burn_s=0.4"]),
        ("imitation", ("demos",), True, []),
        ("rl", ("imitation",), False, ["sleep_s=1.0"]),
        ("rl_seed", ("imitation",), False, ["sleep_s=1.0"]),
        ("perception", (), True, []),
        ("score", ("rl",), False, [])])
    records = run_stages(stages, tmp_path / "run", recipes, "test", jobs=2)
    assert [r["stage"] for r in records] == [s.name for s in stages]
    spans = _spans(timeline)
    overlap = {(a, b) for a in spans for b in spans if a < b
               and spans[a][0] < spans[b][1] and spans[b][0] < spans[a][1]}
    # in list order, two at a time: the seed beside CIRL; nothing beside an alone stage
    assert overlap == {("rl", "rl_seed")}
    for stage in stages:
        assert all(spans[stage.name][0] >= spans[n][1] for n in stage.needs), stage.name
    assert spans["perception"][0] >= max(spans["rl"][1], spans["rl_seed"][1])
    # the CPU time of the stage's worker process is counted with its own
    demos = json.loads((tmp_path / "run" / "demos" / "stage.json").read_text())
    assert demos["cpu_s"] >= 0.35 and demos["wall_s"] >= 0.7
    assert (tmp_path / "run" / "logs" / "rl.log").is_file()
    again = run_stages(stages, tmp_path / "run", recipes, "test", jobs=2)
    assert all(r["skipped"] for r in again) and _spans(timeline) == spans


def test_after_a_failed_stage_the_running_ones_finish_and_no_other_starts(tmp_path):
    recipes, timeline, stages = _timed_stages(tmp_path, [
        ("slow", (), False, ["sleep_s=1.5"]),
        ("broken", (), False, ["sleep_s=0.1", "code=3"]),
        ("after", (), False, [])])
    with pytest.raises(StageError, match=r"stage 'broken' failed \(exit code 3\)"):
        run_stages(stages, tmp_path / "run", recipes, "test", jobs=2)
    spans = _spans(timeline)
    assert set(spans) == {"slow", "broken"} and spans["slow"][1] is not None
    assert (tmp_path / "run" / "slow" / "stage.json").is_file()
    assert not (tmp_path / "run" / "broken" / "stage.json").exists()


def test_a_stage_listed_before_what_it_needs_or_no_jobs_is_refused(tmp_path):
    recipes, _, stages = _timed_stages(tmp_path, [("rl", ("imitation",), False, []),
                                                  ("imitation", (), True, [])])
    with pytest.raises(ValueError, match=r"stage 'rl' needs \['imitation'\], which must "
                                         r"come before it"):
        run_stages(stages, tmp_path / "run", recipes, "test", jobs=2)
    with pytest.raises(ValueError, match=r"jobs=0: the stages run at once must be >= 1"):
        run_stages(stages[1:], tmp_path / "run", recipes, "test", jobs=0)
    assert not (tmp_path / "run").exists()


def _results(rates):
    cells = {c: {t: {"success_rate": r, "episodes": 100,
                     "km_per_infraction": dict.fromkeys(INFRACTION_KINDS)}
                 for t in ("straight", "one_turn", "navigation", "navigation_dynamic")}
             for c, r in rates.items()}
    return cells


def test_the_ordering_findings_are_computed_from_the_results():
    results = {"il": _results({"training": 0.6, "new_town": 0.3}),
               "cirl": _results({"training": 0.5, "new_town": 0.4})}
    findings = ordering_findings(results)
    assert "CIRL above IL: in 4 of 8 cells (0 ties); the paper: CIRL above IL in 7 of 8." \
        in findings
    assert any(f.startswith("IL drops in the new town: mean success 60 %") for f in findings)


def test_ablation_tables_put_the_paper_beside_townbench():
    rows = {name: {"cirl": _results({"training": 0.5, "new_town": 0.25, "new_weather": 1.0,
                                     "new_town_weather": 0.0})} for name in ("none", "reward_x10")}
    text = ablation_tables(rows)
    assert "| CIRL | 50 / 97 | 25 / 71 | 100 / 94 | 0 / 82 |" in text
    assert "| rewards x10 | 25 / 70 | 0 / 82 |" in text


def _listed(key: str, *overrides: str) -> str:
    """A Hydra override setting ``key`` to a list of override strings (quoted)."""
    return f"{key}=[" + ",".join(f"'{o}'" for o in overrides) + "]"


@pytest.fixture(scope="module")
def tiny_pipeline(tmp_path_factory) -> tuple[Path, list[str], subprocess.CompletedProcess]:
    """The whole pipeline at a tiny budget, run once for the tests below: its directory,
    its overrides and the finished process."""
    tmp_path = tmp_path_factory.mktemp("pipeline")
    overrides = [
        "preset=quick",
        _listed("preset.collect_demos", "data.frames=400", "collection.workers=1",
                "collection.envs_per_worker=4", "tasks=[navigation]"),
        _listed("preset.train_il", "il.steps=6", "il.batch_size=8", "il.eval_every_steps=3"),
        _listed("preset.train_rl", "rl.total_frames=120", "rl.warmup_frames=40",
                "rl.critic_warmup_frames=80", "rl.workers=1", "rl.envs_per_worker=2",
                "rl.steps_per_batch=20", "rl.replay_buffer.batch_size=16",
                "rl.eval.every_frames=120", f"rl.eval.poses=[{SHORT_STRAIGHT}]",
                "rl.eval.tasks=[straight]"),
        _listed("preset.train_a2c", "a2c.total_frames=64", "a2c.workers=1",
                "a2c.envs_per_worker=2", "a2c.eval.every_frames=64",
                f"a2c.eval.poses=[{SHORT_STRAIGHT}]",
                "a2c.eval.tasks=[straight]", "a2c.value_cells=[64]"),
        _listed("preset.train_perception", "frames=48", "eval_frames=8", "every_k=3",
                "workers=1", "envs_per_worker=2", "steps=4", "batch_size=8",
                "eval_every_steps=4", "warmup_steps=1"),
        _listed("preset.evaluate", "conditions=[training,new_town]", "tasks=[straight]",
                "poses=1", "weathers=[ClearNoon]", "workers=1", "videos.per_condition=1",
                "videos.frame_every=20"),
        f"hydra.run.dir={tmp_path}"]
    # twelve stages, each its own process: generous for a loaded machine
    return tmp_path, overrides, subprocess.run(
        [sys.executable, "recipes/pipeline.py", *overrides], cwd=ROOT, capture_output=True,
        text=True, timeout=2400)


@pytest.mark.slow
def test_the_pipeline_end_to_end_at_a_tiny_budget(tiny_pipeline):
    tmp_path, overrides, result = tiny_pipeline
    assert result.returncode == 0, result.stderr[-3000:]
    results = json.loads((tmp_path / "results.json").read_text())
    assert list(results) == ["autopilot", "mp", "il", "rl_scratch", "rl_a3c", "cirl"]
    assert all(results[m]["new_town"]["straight"]["episodes"] == 1 for m in results)
    report = (tmp_path / "report.md").read_text()
    assert "preset `quick`" in report and "smoke test" in report
    assert "| Straight |" in report and "Against the paper's ordering" in report
    assert "![learning curves](rl_curves.png)" in report
    assert "MP: perception quality beside success" in report
    assert Image.open(tmp_path / "success_bars.png").size[0] > 400
    stages = [json.loads(p.read_text()) for p in tmp_path.glob("**/stage.json")]
    assert len(stages) == 12 and all(s["wall_s"] > 0 for s in stages)
    # a rerun in the same directory redoes nothing and writes the same tables
    again = subprocess.run([sys.executable, "recipes/pipeline.py", *overrides], cwd=ROOT,
                           capture_output=True, text=True, timeout=900)
    assert again.returncode == 0 and again.stdout.count("skipped") == 12
    assert json.loads((tmp_path / "results.json").read_text()) == results


@pytest.mark.slow
def test_the_ablation_sweep_end_to_end_at_a_tiny_budget(tiny_pipeline, tmp_path):
    """Through the local parallel launcher: the two runs of the sweep at once, from the tiny
    pipeline's demonstrations and imitation actor."""
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    pipeline_dir, _, done = tiny_pipeline
    assert done.returncode == 0, done.stderr[-3000:]
    data, il = pipeline_dir / "demos", pipeline_dir / "train_il"
    result = subprocess.run([
        sys.executable, "recipes/ablations.py", f"il_checkpoint={il / 'checkpoints' / 'best.pt'}",
        f"demos={data}", "names=[none,reward_x10]",
        _listed("train_rl", "rl.total_frames=80", "rl.warmup_frames=40",
                "rl.critic_warmup_frames=40", "rl.workers=1", "rl.envs_per_worker=2",
                "rl.steps_per_batch=20", "rl.replay_buffer.batch_size=16",
                "rl.eval.every_frames=80", "rl.eval.poses=[0]", "rl.eval.tasks=[one_turn]",
                "hydra/launcher=local"),
        _listed("evaluate", "tasks=[one_turn]", "poses=1", "weathers=[ClearNoon]", "workers=1",
                "videos.per_condition=0"),
        f"hydra.run.dir={tmp_path / 'ablations'}"], cwd=ROOT, capture_output=True, text=True,
        timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    out = tmp_path / "ablations"
    # one Hydra multirun, one job directory per ablation, named after it
    assert sorted(p.name for p in (out / "sweep").iterdir() if p.is_dir()) == ["none",
                                                                               "reward_x10"]
    summary = json.loads((out / "sweep" / "reward_x10" / "eval.json").read_text())
    assert summary["frames"] == 80
    launched = (out / "sweep" / "none" / ".hydra" / "hydra.yaml").read_text()
    assert "JoblibLauncher" in launched
    tables = (out / "ablations.md").read_text()
    assert "Table 5" in tables and "Table 7" in tables and "| rewards x10 |" in tables
    results = json.loads((out / "results.json").read_text())
    assert results["none"]["cirl"]["new_town"]["one_turn"]["episodes"] == 1


@pytest.mark.parametrize("preset", ["quick", "default", "paper", "forward"])
def test_every_stage_of_every_preset_composes_with_its_recipe(preset, tmp_path):
    import torchrl.trainers.algorithms.configs  # noqa: F401  torchrl's config nodes

    from cirl_trl.pipeline import pipeline_stages

    with initialize_config_dir(str(CONF), version_base="1.3"):
        chosen = compose("pipeline", overrides=[f"preset={preset}"]).preset
        stages = pipeline_stages(OmegaConf.to_container(chosen), tmp_path)
        actor_lr = {}
        for stage in stages:  # an override of a key the recipe lacks fails here
            cfg = compose(stage.recipe, overrides=list(stage.overrides))
            if preset in ("paper", "forward") and stage.recipe in ("train_il", "train_rl",
                                                                   "train_a2c"):
                assert cfg.model.image_shape == [3, 88, 200]
            if stage.recipe == "train_rl":
                actor_lr[stage.name] = cfg.rl.actor_optimizer.lr
    # the scratch baseline keeps its own actor learning rate (preset.train_scratch), except
    # in the paper's preset, where every RL stage runs at the paper's
    cirl_lr = {"paper": 1.0e-5}.get(preset, 3.0e-6)
    assert actor_lr.pop("train_cirl") == cirl_lr
    if preset != "forward":
        assert actor_lr.pop("train_scratch") == (1.0e-5 if preset == "paper" else 1.0e-6)
    assert set(actor_lr.values()) <= {cirl_lr}  # CIRL's other seeds
    names = [s.name for s in stages]
    # each stage comes after those it needs (run_stages refuses the list otherwise); the
    # multi-threaded trainings run alone
    assert [s.name for s in stages if s.alone] == ["train_il", "train_perception"]
    assert {s.name: s.needs for s in stages if s.name.startswith("score_")}["score_cirl"] == (
        "train_cirl",)
    if preset == "forward":  # only the stages of its four methods
        assert names == ["collect_demos", "train_il", "train_cirl", "score_autopilot",
                         "train_perception", "score_mp", "score_il", "score_cirl"]
        return
    seeds = ["train_cirl_seed1", "train_cirl_seed2"] if preset == "default" else []
    assert names[:9 + len(seeds)] == [
        "collect_demos", "train_il", "train_cirl", "train_scratch", *seeds, "score_autopilot",
        "train_perception", "train_a2c", "score_mp", "score_il"]
    assert ("score_cirl_extras" in names) == (preset == "paper")
    probes = [s for s in stages if s.name.startswith("probe_")]
    if preset == "default":  # CIRL's RL stage with two more seeds, and the probes
        assert [s.name for s in probes] == ["probe_il", "probe_cirl", "probe_cirl_seed1",
                                            "probe_cirl_seed2"]
        assert stages[4].overrides[-1] == "rl.seed=1" and "scope=probe" in probes[-1].overrides
        assert probes[-1].needs == ("train_cirl_seed2",)
    else:
        assert probes == []


def test_a_preset_on_the_forward_camera_puts_every_stage_on_it(tmp_path):
    import torchrl.trainers.algorithms.configs  # noqa: F401  torchrl's config nodes

    from cirl_trl.config import check_config
    from cirl_trl.pipeline import pipeline_stages

    with initialize_config_dir(str(CONF), version_base="1.3"):
        chosen = compose("pipeline", overrides=["preset=default", "preset.camera=forward"])
        stages = pipeline_stages(OmegaConf.to_container(chosen.preset), tmp_path)
        for stage in stages:
            cfg = compose(stage.recipe, overrides=list(stage.overrides))
            check_config(cfg, stage.recipe)  # the recipe's own check passes
            assert cfg.env.base_env.config.camera.kind == "forward", stage.name
            if stage.recipe in ("train_il", "train_rl", "train_a2c"):
                assert cfg.model.image_shape == [3, 88, 200], stage.name
        top_down = pipeline_stages(OmegaConf.to_container(
            compose("pipeline", overrides=["preset=default"]).preset), tmp_path)
    # on the default camera the stages are as they were: no camera overrides at all
    assert not any("camera" in o for s in top_down for o in s.overrides)
    with initialize_config_dir(str(CONF), version_base="1.3"):
        bad = compose("pipeline", overrides=["preset.camera=fisheye"])
    with pytest.raises(ConfigError, match=r"preset\.camera='fisheye': must be one of"):
        check_config(bad, "pipeline")


def test_a_preset_trains_and_scores_only_its_methods(tmp_path):
    from cirl_trl.config import check_config
    from cirl_trl.pipeline import pipeline_stages

    with initialize_config_dir(str(CONF), version_base="1.3"):
        chosen = compose("pipeline", overrides=["preset=quick", "preset.methods=[mp,rl_a3c]"])
        check_config(chosen, "pipeline")
        stages = pipeline_stages(OmegaConf.to_container(chosen.preset), tmp_path)
        # CIRL starts from IL's stage, so cirl alone trains it
        cirl = pipeline_stages(OmegaConf.to_container(compose(
            "pipeline", overrides=["preset=quick", "preset.methods=[cirl]"]).preset), tmp_path)
        seeds = compose("pipeline", overrides=["preset.methods=[il]"])  # rl_seeds [1, 2]
        empty = compose("pipeline", overrides=["preset.methods=[]"])
        unknown = compose("pipeline", overrides=["preset.methods=[il,pid]"])
    assert [s.name for s in stages] == ["train_perception", "train_a2c", "score_mp",
                                        "score_rl_a3c"]
    assert [s.name for s in cirl] == ["collect_demos", "train_il", "train_cirl", "score_cirl"]
    with pytest.raises(ConfigError, match=r"preset\.rl_seeds=\[1, 2\]: .* needs cirl in "
                                          r"preset\.methods \(\['il'\]\)"):
        check_config(seeds, "pipeline")
    for bad in (empty, unknown):
        with pytest.raises(ConfigError, match=r"preset\.methods=.*: must be a non-empty list "
                                              r"of distinct methods from autopilot, mp, il"):
            check_config(bad, "pipeline")


@pytest.mark.parametrize("launcher, plugin, target", [
    ("local", "hydra_plugins.hydra_joblib_launcher", "JoblibLauncher"),
    ("slurm", "hydra_plugins.hydra_submitit_launcher", "SlurmLauncher"),
    ("ray_cluster", "hydra_plugins.hydra_ray_launcher", "RayLauncher"),
])
def test_each_launcher_config_composes_with_its_plugin(launcher, plugin, target):
    pytest.importorskip(plugin)
    import torchrl.trainers.algorithms.configs  # noqa: F401  torchrl's config nodes
    from hydra import compose, initialize

    with initialize(config_path="../conf", version_base="1.3"):
        cfg = compose("train_rl", overrides=[f"hydra/launcher={launcher}"],
                      return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith(target)
    if launcher == "slurm":
        for key in ("partition", "timeout_min", "cpus_per_task", "gpus_per_node", "mem_gb",
                    "array_parallelism"):
            assert key in cfg.hydra.launcher, key


def test_an_unknown_launcher_lists_the_valid_ones():
    import torchrl.trainers.algorithms.configs  # noqa: F401  torchrl's config nodes
    from hydra import compose, initialize

    with initialize(config_path="../conf", version_base="1.3"), pytest.raises(
            Exception, match=r"(?s)Could not find 'hydra/launcher/pbs'.*local.*slurm"):
        compose("train_rl", overrides=["hydra/launcher=pbs"], return_hydra_config=True)


@pytest.mark.slow
def test_help_shows_the_project_groups_and_the_config():
    result = subprocess.run([sys.executable, "recipes/evaluate.py", "--help"], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    for text in ("== The project's config groups", "logger", "collector", "hydra/launcher",
                 "== This recipe's config ==", "conditions:"):
        assert text in result.stdout, text
