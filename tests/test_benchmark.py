"""Closed-loop episodes in worker processes, the suite's bookkeeping and its tables."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import torch
from _kill import kill_when
from _routes import SHORT_DYNAMIC, SHORT_STRAIGHT
from PIL import Image
from tensordict.nn import TensorDictModule

from cirl_trl.benchmark import evaluate, results_markdown
from cirl_trl.benchmark.report import write_report
from cirl_trl.benchmark.suite import suite_episodes
from cirl_trl.benchmark.throughput import scoring_town_steps
from cirl_trl.envs.conditions import ALL_CONDITIONS
from cirl_trl.envs.overview import write_gif
from cirl_trl.envs.town_env import TownEnv
from cirl_trl.evaluation import autopilot_policy, run_episodes
from cirl_trl.evaluation.episodes import drive_episodes, make_episode_env
from cirl_trl.evaluation.infractions import INFRACTION_KINDS
from cirl_trl.evaluation.videos import (
    MAX_FRAME_EVERY,
    record_batch,
    record_episodes,
    video_episodes,
)
from cirl_trl.processes import PRELOADED, worker_context

ROUTES = [
    {"town": "town1", "task": "one_turn", "pose_index": 3},
    {"town": "town2", "task": "one_turn", "pose_index": 9},
    {"town": "town1", "task": "navigation_dynamic", "pose_index": 5, "weather": "WetNoon"},
    {"town": "town2", "task": "navigation_dynamic", "pose_index": 11},
]


def test_the_expert_completes_fixed_routes_without_collisions():
    results = run_episodes(autopilot_policy(), {}, ROUTES, envs_per_worker=2, workers=2,
                           expert=True, progress=False)
    assert [r["success"] for r in results] == [True] * len(ROUTES)
    for r in results:
        assert r["collision_vehicle"] == r["collision_pedestrian"] == r["collision_static"] == 0
        assert not r["collided"]
        assert r["distance_km"] > 0.05 and r["steps"] > 0
        # ends within 2 m of the goal of a route of at least 50 m, with no penalty
        assert 0.96 < r["route_completion"] <= 1.0
        assert r["driving_score"] == r["route_completion"]
        assert 5.0 < r["average_speed_kmh"] < 60.0


def test_results_have_the_suite_layout():
    results = evaluate(autopilot_policy(), {}, ["new_weather"], ["straight"], poses=2,
                       expert=True, workers=1, envs_per_worker=4, progress=False)
    cell = results["new_weather"]["straight"]
    assert cell["episodes"] == 4  # two test weathers x two poses
    assert 0.0 <= cell["success_rate"] <= 1.0
    assert set(cell["by_weather"]) == {"WetCloudyNoon", "SoftRainSunset"}


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"conditions": ["rainy_town"], "tasks": ["straight"]}, "valid conditions"),
    ({"conditions": ["training"], "tasks": ["parking"]}, "valid tasks"),
    ({"conditions": ["training"], "tasks": ["straight"], "poses": 26}, "poses=26"),
])
def test_bad_suite_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        evaluate(autopilot_policy(), {}, expert=True, progress=False, **kwargs)


def test_weathers_replace_the_conditions_sets():
    results = evaluate(autopilot_policy(), {}, ["training"], ["straight"], poses=1,
                       expert=True, workers=1, envs_per_worker=2, progress=False,
                       weathers=["SoftRainNoon"])
    assert results["training"]["straight"]["episodes"] == 1
    with pytest.raises(ValueError, match="valid weathers"):
        evaluate(autopilot_policy(), {}, ["training"], ["straight"], expert=True,
                 progress=False, weathers=["Snow"])


class _SteerRight(torch.nn.Module):
    """Full right lock at a crawl: the car leaves its lane and climbs the sidewalk."""

    def forward(self, speed: torch.Tensor) -> torch.Tensor:
        return torch.tensor([1.0, 0.4, 0.0]).expand(*speed.shape[:-1], 3)


def test_infractions_are_counted_once_each_as_carlas_metrics_count_them():
    policy = TensorDictModule(_SteerRight(), in_keys=["speed"], out_keys=["action"])
    [result] = run_episodes(policy, {}, [{"task": "straight", "pose_index": SHORT_STRAIGHT}],
                            workers=1, envs_per_worker=1, progress=False)
    assert not result["success"]
    # onto the sidewalk and against what stands there for the rest of the budget: one of each
    assert result["offroad"] == result["collision_static"] == 1 and result["collided"]
    assert result["driving_score"] == pytest.approx(0.65 * result["route_completion"])


def test_out_of_reach_episodes_end_early_with_the_full_budgets_successes():
    """The scoring's default ends a failure once its goal is out of reach: the autopilot's
    results are those of the full budget, a car against the sidewalk stops sooner."""
    routes = [{"task": "straight", "pose_index": SHORT_STRAIGHT},
              {"task": "one_turn", "pose_index": 3}]
    steer_right = TensorDictModule(_SteerRight(), in_keys=["speed"], out_keys=["action"])
    for policy, expert in ((autopilot_policy(), True), (steer_right, False)):
        full, early = (run_episodes(policy, {}, routes, workers=1, expert=expert,
                                    progress=False, full_budget=full_budget)
                       for full_budget in (True, False))
        assert [r["success"] for r in early] == [r["success"] for r in full] == [expert] * 2
        assert not any(r["out_of_reach"] for r in full)
        if expert:
            assert early == full
            continue
        for e, f in zip(early, full, strict=True):
            assert e["out_of_reach"] and e["steps"] < f["steps"]
            assert e["distance_km"] <= f["distance_km"]
            assert e["collision_static"] == f["collision_static"] == 1


def test_a_collision_in_a_static_task_counts_nothing_in_corl2017s_table():
    policy = TensorDictModule(_SteerRight(), in_keys=["speed"], out_keys=["action"])
    results = evaluate(policy, {}, ["training"], ["straight", "navigation_dynamic"], poses=1,
                       workers=1, envs_per_worker=2, progress=False, weathers=["ClearNoon"])
    static, dynamic = results["training"]["straight"], results["training"]["navigation_dynamic"]
    # both fail, pinned against the sidewalk, and end once their goals are out of reach
    assert static["out_of_reach_episodes"] == dynamic["out_of_reach_episodes"] == 1
    assert ("2 failed episodes ended once the goal was out of reach"
            in results_markdown({"steer_right": results}))
    assert static["infractions"]["collision_static"] == 0
    assert static["km_per_infraction"]["collision_static"] is None
    assert dynamic["infractions"]["collision_static"] == 1
    for cell in (static, dynamic):
        assert cell["infractions"]["offroad"] == 1
        # the Leaderboard's score counts collisions in every task
        assert cell["driving_score"] == pytest.approx(0.65 * cell["route_completion"])
        assert cell["nocrash_success_rate"] == cell["corl2017_success_rate"] == 0


def test_episode_results_do_not_depend_on_the_batching():
    routes = [{"task": "navigation_dynamic", "pose_index": p} for p in SHORT_DYNAMIC[:2]]
    one = run_episodes(autopilot_policy(), {}, routes, envs_per_worker=2, workers=1,
                       expert=True, seed=5, progress=False)
    split = run_episodes(autopilot_policy(), {}, routes, envs_per_worker=1, workers=2,
                         expert=True, seed=5, progress=False)
    assert one == split


def test_a_jobs_next_episode_takes_the_town_of_one_that_ended():
    """Five episodes through two towns, each next one reset in a town whose episode has
    ended while the other drives on, longest route first, are driven as each in a town of
    its own from the start (the autopilot's action for a town depends on that town alone)."""
    routes = [{"task": "straight", "pose_index": SHORT_STRAIGHT},
              {"task": "navigation_dynamic", "pose_index": SHORT_DYNAMIC[0]},
              {"town": "town2", "task": "one_turn", "pose_index": 9},
              {"task": "straight", "pose_index": 0, "weather": "WetNoon"},
              {"task": "straight", "pose_index": SHORT_STRAIGHT, "weather": "HardRainNoon"}]
    env = make_episode_env({}, routes, expert=True)
    env.set_seed(5)
    apart = drive_episodes(env, autopilot_policy())
    refilled = run_episodes(autopilot_policy(), {}, routes, envs_per_worker=2, workers=1,
                            expert=True, seed=5, progress=False)
    assert refilled == apart and all(r["success"] for r in apart)


def test_a_worker_starts_with_the_project_imported():
    """The pools' workers are forked from a server that imported the project once; a
    spawned worker would start bare and import it all again (5-8 s of a core each)."""
    # builtins only: unpickling the task imports nothing, so what is loaded was preloaded
    probe = f"[m in __import__('sys').modules for m in {list(PRELOADED)!r} + ['torchrl']]"
    with ProcessPoolExecutor(2, worker_context()) as pool:
        assert list(pool.map(eval, [probe] * 2)) == [[True] * (len(PRELOADED) + 1)] * 2


_BURN_S = 1.5
_POOL_SCRIPT = f"""
import resource
from concurrent.futures import ProcessPoolExecutor
from cirl_trl.processes import worker_context

BURN = "import time\\nend = time.process_time() + {_BURN_S}\\nwhile time.process_time() < end: pass"
if __name__ == "__main__":
    context = worker_context()
    context.set_forkserver_preload([])  # a server that imports nothing starts in a moment
    with ProcessPoolExecutor(1, context) as pool:
        pool.submit(exec, BURN).result()
    own = resource.getrusage(resource.RUSAGE_SELF)
    print(own.ru_utime + own.ru_stime)
"""


def test_a_pools_worker_time_counts_for_whoever_waits_for_the_process():
    """A pipeline stage's ``cpu_s`` (its recipe's process and what that process waited
    for) holds its pool workers' CPU time: they are the fork server's children, and the
    server is waited for at exit."""
    process = subprocess.Popen([sys.executable, "-c", _POOL_SCRIPT], stdout=subprocess.PIPE)
    own_s = float(process.stdout.read())
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    assert process.returncode == 0
    assert usage.ru_utime + usage.ru_stime - own_s >= _BURN_S


def test_an_ended_episodes_autopilot_is_not_asked_again_while_its_batch_drives():
    # the shortest straight route and a longer one in one batch: the first ends and stands
    routes = [{"task": "straight", "pose_index": SHORT_STRAIGHT},
              {"task": "straight", "pose_index": 0}]
    env = make_episode_env({}, routes, expert=True)
    env.set_seed(0)
    asked = [0, 0]
    for k, autopilot in enumerate(env.autopilots):
        def counted(k: int = k, act=autopilot.act) -> np.ndarray:
            asked[k] += 1
            return act()
        autopilot.act = counted
    results = drive_episodes(env, autopilot_policy())
    steps = [r["steps"] for r in results]
    assert steps[0] < steps[1]
    assert asked == [s + 1 for s in steps]  # at the reset, then once per step it drove


def test_suite_episode_counts_per_cell():
    counts = {}
    for condition, task, _ in suite_episodes(list(ALL_CONDITIONS), ["straight", "one_turn",
                                                                    "navigation",
                                                                    "navigation_dynamic"]):
        counts[condition, task] = counts.get((condition, task), 0) + 1
    for task in ("straight", "one_turn", "navigation", "navigation_dynamic"):
        assert counts["training", task] == counts["new_town", task] == 100  # 4 weathers x 25
        assert counts["new_weather", task] == counts["new_town_weather", task] == 50
        assert counts["new_weather2", task] == counts["new_town_weather2", task] == 100
        assert counts["weathers_town1", task] == counts["weathers_town2", task] == 125
    # the new paths are Navigation routes only
    assert counts["new_path", "navigation"] == counts["new_town_path2", "navigation_dynamic"] == 100
    assert ("new_path", "straight") not in counts
    with pytest.raises(ValueError, match="routes only for tasks"):
        suite_episodes(["new_path"], ["straight"])


def test_weathers_per_condition_keeps_the_first_of_each_conditions_own_set():
    conditions = ["training", "new_weather"]
    episodes = suite_episodes(conditions, ["one_turn"], poses=2, weathers_per_condition=1)
    assert [(c, e["weather"]) for c, _, e in episodes] == [
        (c, ALL_CONDITIONS[c].weathers[0]) for c in conditions for _ in range(2)]
    assert ALL_CONDITIONS["training"].weathers[0] != ALL_CONDITIONS["new_weather"].weathers[0]
    two = suite_episodes(conditions, ["one_turn"], poses=1, weathers_per_condition=2)
    assert [e["weather"] for _, _, e in two] == [
        w for c in conditions for w in ALL_CONDITIONS[c].weathers[:2]]
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match=rf"weathers_per_condition={bad!r} must be null"):
            suite_episodes(conditions, ["one_turn"], weathers_per_condition=bad)


def test_results_json_schema(tmp_path):
    results = evaluate(autopilot_policy(), {}, ["new_town_weather"], ["one_turn"], poses=1,
                       expert=True, workers=1, envs_per_worker=2, progress=False)
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"autopilot": results}))
    cell = json.loads(path.read_text())["autopilot"]["new_town_weather"]["one_turn"]
    assert cell["episodes"] == 2 and isinstance(cell["episodes"], int)
    assert 0.0 <= cell["success_rate"] <= 1.0
    assert set(cell["km_per_infraction"]) == set(INFRACTION_KINDS)
    for kind, km in cell["km_per_infraction"].items():
        count = cell["infractions"][kind]
        assert (km is None) == (count == 0)
        if km is not None:
            assert km == pytest.approx(cell["distance_km"] / count)
    assert cell["distance_km"] > 0
    assert 0.96 < cell["route_completion"] <= 1.0
    assert cell["driving_score"] == pytest.approx(cell["route_completion"])
    assert cell["average_speed_kmh"] > 5.0


def _cell(rate: float, episodes: int = 100) -> dict:
    return {"success_rate": rate, "episodes": episodes, "distance_km": 2.0,
            "route_completion": 0.5, "driving_score": 0.25, "average_speed_kmh": 18.04,
            "infractions": dict.fromkeys(INFRACTION_KINDS, 0) | {"offroad": 4},
            "km_per_infraction": dict.fromkeys(INFRACTION_KINDS) | {"offroad": 0.5},
            "by_weather": {}}


def test_results_md_renders_a_hand_made_results_file():
    results = {"il": {"training": {"straight": _cell(0.95), "one_turn": _cell(0.885)},
                      "new_town": {"straight": _cell(0.5)}},
               "cirl": {"training": {"straight": _cell(1.0), "one_turn": _cell(0.97)},
                        "new_town": {"straight": _cell(0.71)}}}
    text = results_markdown(results)
    assert ("| Task | Training<br>IL | Training<br>CIRL | New town<br>IL | New town<br>CIRL |"
            in text)
    assert "| Straight | 95 | 100 | 50 | 71 |" in text
    assert "| One turn | 88 | 97 |  |  |" in text
    assert "| Training | Straight | 2.00 | 18.0 |  | 0.5 |  |  |  |" in text
    assert "| Straight | 50 / 25 | 50 / 25 | 50 / 25 | 50 / 25 |" in text  # completion / score
    assert "Table 3" not in text  # no extra settings in these results


def test_the_report_shows_route_completion_and_driving_score_beside_success(tmp_path):
    results = {"il": {c: {"straight": _cell(0.95)} for c in ("training", "new_town")}}
    stage = {"stage": "score_il", "wall_s": 60.0, "finished": "2026-12-23T12:00:00",
             "commit": "abc", "command": "python recipes/evaluate.py"}
    report = write_report(tmp_path, {"name": "tiny", "camera": "top_down"}, "pipeline", [stage],
                          results)
    text = report.read_text()
    success = text.index("| Straight | 95 | 95 |")
    completion = text.index("| Straight | 50 / 25 | 50 / 25 |")
    assert success < completion < text.index("Against the paper's ordering")


def test_the_report_gives_the_runs_span_beside_the_sum_of_its_stages(tmp_path):
    results = {"il": {c: {"straight": _cell(0.95)} for c in ("training", "new_town")}}
    stages = [{"stage": name, "wall_s": 600.0, "finished": finished, "commit": "abc",
               "command": "python recipes/evaluate.py"}
              for name, finished in (("score_il", "2026-12-23T12:10:00"),
                                     ("score_cirl", "2026-12-23T12:15:00"))]
    report = write_report(tmp_path, {"name": "tiny", "camera": "top_down", "jobs": 2},
                          "pipeline", stages, results)
    assert ("the first stage's start to the last one's end: 15 min 00 s (a resumed run's "
            "pauses included); the stages' own times add up to 20 min 00 s, up to 2 running "
            "at once") in report.read_text()


def test_the_report_puts_the_rl_seeds_probe_beside_imitation(tmp_path):
    def probe(straight: float, nd: float) -> dict:
        return {c: {"straight": _cell(straight, 12), "navigation_dynamic": _cell(nd, 12)}
                for c in ("training", "new_town")}

    probes = {"il": probe(1.0, 0.5), "cirl": probe(1.0, 0.75), "cirl_seed1": probe(0.5, 1.0)}
    results = {"il": {"training": {"straight": _cell(1.0)}}}
    text = write_report(tmp_path, {"name": "tiny", "camera": "top_down"}, "pipeline", [], results,
                        probes=probes).read_text()
    section = text.split("## CIRL's RL stage over seeds: the probe")[1]
    assert "| Policy | Straight | Nav. dynamic | all (48 episodes) |" in section
    assert "| IL | 100.0 | 50.0 | 75.0 |" in section
    assert "| CIRL, rl.seed=1 | 50.0 | 100.0 | 75.0 |" in section
    assert ("| CIRL, mean of 2 seeds (lowest - highest) | 75.0 (50.0 - 100.0) | "
            "87.5 (75.0 - 100.0) | 81.2 (75.0 - 87.5) |") in section


def test_results_scored_before_route_completion_render_with_those_cells_blank():
    # results files written before route completion and the driving score lack both keys
    old = {k: v for k, v in _cell(0.53).items() if k not in ("route_completion", "driving_score")}
    results = {"mp": {"training": {"straight": old}},
               "il": {"training": {"straight": _cell(0.95)}}}
    text = results_markdown(results)
    assert "| Straight | 53 | 95 |" in text
    table = text.split("## Route completion / driving score (%)")[1].split("##")[0]
    assert "| Straight |  | 50 / 25 |" in table


def test_an_episode_video_shows_the_camera_and_the_overview(tmp_path):
    [(condition, episode)] = video_episodes(["new_town"], ["straight"], 1)
    assert condition == "new_town" and episode["town"] == "town2"
    [out] = record_batch(autopilot_policy(), {}, [(episode, tmp_path / "ep.gif")], expert=True,
                         frame_every=10)
    gif = Image.open(out["video"])
    assert out["success"] and gif.n_frames == out["steps"] // 10 + 2
    assert gif.size[0] > gif.size[1]


def test_a_gif_frame_longer_than_the_format_allows_is_refused_before_writing(tmp_path):
    frame = np.zeros((4, 4, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match=r"fps=0.001: a GIF frame lasts at most 655.35 s"):
        write_gif([frame], tmp_path / "slow.gif", fps=0.001)
    assert list(tmp_path.iterdir()) == []
    assert Image.open(write_gif([frame], tmp_path / "ok.gif", fps=1 / 655)).n_frames == 1
    [(_, episode)] = video_episodes(["training"], ["straight"], 1)
    with pytest.raises(ValueError, match=rf"frame_every={MAX_FRAME_EVERY + 1} must be in "
                                         rf"\[1, {MAX_FRAME_EVERY}\]"):
        record_batch(autopilot_policy(), {}, [(episode, tmp_path / "never.gif")], expert=True,
                     frame_every=MAX_FRAME_EVERY + 1)
    assert not (tmp_path / "never.gif").exists()


def test_videos_recorded_over_two_workers_match_one_process(tmp_path):
    """Two batches of one town against one batch of two: the same frames."""
    chosen = video_episodes(["training", "new_town"], ["navigation_dynamic"], 1)
    jobs = [(episode, tmp_path / f"{i}.gif") for i, (_, episode) in enumerate(chosen)]
    apart = record_episodes(autopilot_policy(), {}, jobs, expert=True, frame_every=20, workers=2)
    gifs = [Path(job[1]).read_bytes() for job in jobs]
    here = record_episodes(autopilot_policy(), {}, jobs, expert=True, frame_every=20, workers=1)
    assert apart == here and [o["video"] for o in here] == [str(p) for _, p in jobs]
    assert gifs == [Path(job[1]).read_bytes() for job in jobs]  # the same frames, byte for byte


ROOT = Path(__file__).resolve().parents[1]
SCORING = [sys.executable, "recipes/evaluate.py", "policy=autopilot", "conditions=[training]",
           "tasks=[straight]", "poses=3", "weathers=[ClearNoon]", "workers=1",
           "envs_per_worker=1", "job_batches=1", "videos.per_condition=0"]


@pytest.mark.slow
def test_a_killed_scoring_goes_on_from_its_journal_to_the_same_results(tmp_path):
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    journal = killed / "episodes.jsonl"
    kill_when([*SCORING, f"hydra.run.dir={killed}"],
              lambda: journal.exists() and len(journal.read_text().splitlines()) >= 2,
              "journaled episode")
    journaled = len(journal.read_text().splitlines()) - 1
    assert 1 <= journaled < 3 and not (killed / "results.json").exists()
    for run in (killed, whole):
        result = subprocess.run([*SCORING, f"hydra.run.dir={run}"], cwd=ROOT,
                                capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr[-3000:]
    resumed, never = (json.loads((run / "results.json").read_text()) for run in (killed, whole))
    assert resumed == never and resumed["autopilot"]["training"]["straight"]["episodes"] == 3
    # the rerun's rate counts only the episodes it drove itself
    speed, whole_speed = (json.loads((run / "scoring.json").read_text()) for run in (killed, whole))
    assert whole_speed["resumed_steps"] == 0
    assert 0 < speed["resumed_steps"] < whole_speed["steps"]
    assert speed["steps"] + speed["resumed_steps"] == whole_speed["steps"]
    assert len(journal.read_text().splitlines()) == 1 + 3

    other = subprocess.run([*SCORING, "seed=7", f"hydra.run.dir={killed}"], cwd=ROOT,
                           capture_output=True, text=True, timeout=300)
    assert other.returncode != 0 and "Traceback" not in other.stderr
    assert "holds the episodes of another scoring: seed=0 there, 7 now" in other.stderr
    literal = subprocess.run([*SCORING, "full_budget=true", f"hydra.run.dir={killed}"],
                             cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert literal.returncode != 0
    assert "another scoring: full_budget=False there, True now" in literal.stderr


def test_the_scoring_throughput_refuses_more_steps_than_an_episode_lasts():
    """The scoring figures (bench_env's (e), (f) and (i)) drive the towns on MP's rules, so
    an episode can end: more steps than the first one lasts are refused, naming the value."""
    figures = scoring_town_steps(TownEnv.default_config(), envs=2, steps=20)
    assert set(figures) == {"town_step_ms", "mp_rules_ms", "mp_perception_float32_ms",
                            "mp_perception_bfloat16_ms"}
    assert all(v > 0 for v in figures.values())
    # a coarse camera: the nets' cost per step is what makes this drive slow (bfloat16 has
    # no native arithmetic on AVX2-only CPUs)
    coarse = TownEnv.default_config()
    coarse["camera"] = {**coarse["camera"], "height_px": 20, "width_px": 24, "m_per_px": 2.0}
    with pytest.raises(ValueError, match=r"scoring_steps=5000: an episode ended at step \d+"):
        scoring_town_steps(coarse, envs=1, steps=5000, precisions=("float32",))
    with pytest.raises(ValueError, match=r"precisions=\['float16'\]: each must be one of "
                                         r"float32, bfloat16"):
        scoring_town_steps(coarse, envs=1, steps=1, precisions=("float16",))
