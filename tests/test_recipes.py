"""Every recipe runs for real, tiny, in a subprocess, and leaves its files on disk (the
stages the pipeline chains, from collect_demos to evaluate, in tests/test_pipeline.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from cirl_trl.models.precision import cpu_has_bfloat16

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _run(recipe: str, *overrides: str) -> str:
    result = subprocess.run([sys.executable, f"recipes/{recipe}", *overrides], cwd=ROOT,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_drive_writes_a_video(tmp_path):
    out = _run("drive.py", "max_steps=40", "frame_every=4", f"hydra.run.dir={tmp_path}")
    assert "success" in out
    gif = Image.open(tmp_path / "episode.gif")
    assert gif.n_frames == 11  # the reset frame and every 4th of 40 steps
    assert gif.size[0] > gif.size[1]  # camera view beside the overview


def test_drive_random_in_the_new_town(tmp_path):
    _run("drive.py", "driver=random", "max_steps=20", "env.base_env.config.town=town2",
         "env.base_env.config.weather=SoftRainSunset", f"hydra.run.dir={tmp_path}")
    assert (tmp_path / "episode.gif").stat().st_size > 0


def test_bench_env_prints_the_table_and_writes_json(tmp_path):
    out = _run("bench_env.py", "stock_steps=20", "town_steps=100", "collector_frames=400",
               "num_envs=2", "camera_frames=50", "scoring_envs=2", "scoring_steps=5",
               f"hydra.run.dir={tmp_path}")
    assert "(c) / (a) =" in out and "(f) MP's rules on the true labels" in out
    assert "(i) MP's perception, its segmentation net on the camera images" in out
    assert "(h) forward camera alone, 88 x 200" in out and "(e') as town steps/s:" in out
    written = json.loads((tmp_path / "bench_env.json").read_text())
    scoring = written["scoring_ms_per_town_step"]
    assert set(scoring) == {"top_down", "forward"}
    # the net timed in the formats this CPU computes natively only
    assert all(set(s) == {"town_step_ms", "mp_rules_ms", "mp_perception_float32_ms",
                          *(["mp_perception_bfloat16_ms"] if cpu_has_bfloat16() else [])}
               for s in scoring.values())
    assert ("not timed in bfloat16" in out) == (not cpu_has_bfloat16())
    assert all(v > 0 for s in scoring.values() for v in s.values())
    figures = written["steps_per_s"]
    assert set(figures) == {"stock_intersection", "empty_town", "navigation_dynamic",
                            "navigation_dynamic_collector", "navigation_dynamic_forward",
                            "camera_top_down", "camera_forward"}
    assert all(v > 0 for v in figures.values())
    rounds = written["rounds_steps_per_s"]  # the default 3 rounds of (a), (c) and (c')
    assert {k: len(v) for k, v in rounds.items()} == {
        "stock_intersection": 3, "navigation_dynamic": 3, "navigation_dynamic_forward": 3}
    assert all(figures[k] == sorted(v)[1] for k, v in rounds.items())  # the median round
    assert 0 <= written["forward_still_fraction"] <= 1


def test_bench_rl_times_the_stages_update_beside_plain_pytorch(tmp_path):
    out = _run("bench_rl.py", "updates=4", "rounds=2", "buffer_frames=600",
               "train_rl=['rl.replay_buffer.batch_size=32']", f"hydra.run.dir={tmp_path}")
    assert "stage / plain =" in out and "stage / plain with the stage's Adam =" in out
    figures = json.loads((tmp_path / "bench_rl.json").read_text())
    # the stage's fused Adam differs from the reference's foreach: a second reference has it
    assert figures["stage_adam"] == {"fused": True}
    assert {k: len(v) for k, v in figures["updates_per_s"].items()} == {
        "stage": 2, "plain": 2, "plain_stage_adam": 2}
    assert figures["batch_size"] == 32 and figures["ratio"] > 0
    assert figures["ratio_stage_adam"] > 0


def test_render_sheets_writes_the_pngs(tmp_path):
    _run("render_sheets.py", f"out_dir={tmp_path}", f"hydra.run.dir={tmp_path / 'run'}")
    weathers = Image.open(tmp_path / "weathers.png")
    assert weathers.size[0] > weathers.size[1] and (tmp_path / "towns.png").exists()


def test_train_rl_on_a_gymnasium_env_and_plot_its_curve(tmp_path):
    _run("train_rl.py", "env=gymnasium", "env.id=MountainCarContinuous-v0", "model=mlp",
         "init=scratch", "rl.total_frames=400", "rl.warmup_frames=100", "rl.workers=1",
         "rl.steps_per_batch=50", "rl.eval.every_frames=200", "rl.eval.episodes=1",
         f"hydra.run.dir={tmp_path / 'rl'}")
    summary = json.loads((tmp_path / "rl" / "eval.json").read_text())
    assert summary["metric"] == "mean_return" and len(summary["history"]) == 2
    out = _run("plot_rl_curves.py", f"runs={{scratch: {tmp_path / 'rl'}}}",
               f"out={tmp_path / 'curves.png'}", f"hydra.run.dir={tmp_path / 'plot'}")
    assert "written" in out and Image.open(tmp_path / "curves.png").size[0] > 300
