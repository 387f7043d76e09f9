"""The modular pipeline's perception: labels that match the pixels, a net that learns
them, its checkpoint, its IoU file, and a run that resumes."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torchrl.trainers.algorithms.configs  # noqa: F401  registers torchrl's logger nodes
from hydra import compose, initialize
from torchrl.envs.utils import check_env_specs

from cirl_trl.config import check_config
from cirl_trl.envs.conditions import CONDITIONS
from cirl_trl.envs.raster import SemanticClass
from cirl_trl.envs.torchrl_env import make_town_env
from cirl_trl.envs.town_env import TownEnv
from cirl_trl.errors import ConfigError
from cirl_trl.modular.segmentation import (
    CLASS_NAMES,
    NUM_CLASSES,
    SegmentationNet,
    load_perception,
    mean_iou,
    predict_labels,
    save_perception,
)
from cirl_trl.modular.train import train_perception
from tests._kill import kill_when

ROOT = Path(__file__).resolve().parents[1]
TINY = ["frames=120", "eval_frames=16", "every_k=3", "workers=1", "envs_per_worker=2",
        "steps=40", "batch_size=12", "warmup_steps=5", "eval_every_steps=10",
        "log_every_steps=10", "device=cpu", "num_threads=1"]


def _recipe(run_dir: Path, *overrides: str) -> str:
    result = subprocess.run([sys.executable, "recipes/train_perception.py", *TINY, *overrides,
                             f"hydra.run.dir={run_dir}"], cwd=ROOT, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def _compose(*overrides: str):
    with initialize(config_path="../conf", version_base="1.3"):
        return compose("train_perception", overrides=list(overrides))


def _train_here(run_dir: Path) -> dict:
    """The recipe's run, in this process (with the recipe's one thread)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return train_perception(_compose(*TINY), run_dir, progress=False)
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("perception")
    _recipe(run_dir)
    return run_dir


@pytest.mark.parametrize("town", ["town1", "town2"])
def test_labels_are_the_classes_of_exactly_the_camera_pixels(town):
    env = TownEnv({"town": town, "task": "navigation_dynamic", "labels": True,
                   "terminate_on_collision": False})
    rng = np.random.default_rng(0)
    seen = np.zeros(NUM_CLASSES, dtype=int)
    for episode in range(6):
        obs, _ = env.reset(seed=episode)
        for step in range(30):
            if step % 3 == 0:
                ego = env.ego
                colours = env.camera.render(env.raster, ego.position, ego.heading,
                                            *env._agents)
                labels = env.camera.render(env.raster, ego.position, ego.heading,
                                           *env._agents, semantic=True)
                np.testing.assert_array_equal(obs["labels"], labels)
                codes = env.camera.render_batch(env.raster, ego.position[None],
                                                np.array([ego.heading]), [env._agents[0]],
                                                [env._agents[1]], "codes")[0]
                np.testing.assert_array_equal(env.raster.look.code_class[codes], labels)
                np.testing.assert_array_equal(env.raster.look.palette[codes], colours)
                assert obs["labels"].dtype == np.uint8
                assert obs["labels"] in env.observation_space["labels"]
                seen += np.bincount(labels.ravel(), minlength=NUM_CLASSES)
            action = [rng.uniform(-0.3, 0.3), rng.uniform(0.3, 1.0), 0.0]
            obs, *_ = env.step(np.array(action))
    assert (seen > 0).all(), dict(zip(CLASS_NAMES, seen, strict=True))  # traffic included


def test_the_batched_env_observes_labels_only_when_asked():
    env = make_town_env(num_envs=2, labels=True, task="navigation_dynamic")
    check_env_specs(env)
    td = env.rollout(3, break_when_any_done=False)
    assert td.get(("next", "labels")).shape == (2, 3, 80, 96)
    assert "labels" not in make_town_env(num_envs=1).reset()


@pytest.mark.slow
def test_a_tiny_run_writes_the_net_and_the_iou_of_every_condition(tiny_run, tmp_path):
    net, payload = load_perception(tiny_run / "checkpoints" / "perception.pt")
    assert not net.training and payload["steps"] == 40
    results = json.loads((tiny_run / "iou.json").read_text())
    assert set(results) == set(CONDITIONS)
    for result in results.values():
        assert result["frames"] == 16 and 0.0 <= result["mean_iou"] <= 1.0
        assert set(result["per_class"]) == set(CLASS_NAMES)
        assert all(v is None or 0.0 <= v <= 1.0 for v in result["per_class"].values())
    assert "| New town/weather | 16 |" in (tiny_run / "iou.md").read_text()
    # the stored net is the one scored, and a save/load round trip predicts the same
    held_out = np.load(tiny_run / "frames" / "training.npz")
    predicted = predict_labels(net, held_out["image"])
    _, mean = mean_iou(predicted, held_out["labels"])
    assert mean == pytest.approx(results["training"]["mean_iou"], abs=1e-12)
    save_perception(tmp_path / "again.pt", net)
    again, _ = load_perception(tmp_path / "again.pt")
    assert torch.equal(predict_labels(again, held_out["image"]), predicted)


@pytest.mark.slow
def test_a_tiny_run_learns_the_labels(tiny_run):
    train = np.load(tiny_run / "frames" / "train.npz")
    net, _ = load_perception(tiny_run / "checkpoints" / "perception.pt")
    torch.manual_seed(0)
    untrained = SegmentationNet(**net.config).eval()
    _, before = mean_iou(predict_labels(untrained, train["image"]), train["labels"])
    per_class, after = mean_iou(predict_labels(net, train["image"]), train["labels"])
    assert after > before + 0.2, (before, after)
    assert per_class[SemanticClass.ROAD] > 0.5


def test_the_net_takes_any_image_size():
    net = SegmentationNet().eval()
    for h, w in ((80, 96), (33, 50)):
        assert net(torch.rand(2, 3, h, w)).shape == (2, NUM_CLASSES, h, w)


@pytest.mark.parametrize("override, message", [
    ("batch_size=0", r"batch_size=0: must be >= 1"),
    ("tasks=[parking]", r"tasks=\['parking'\]: must be a non-empty list"),
    ("model.channels=[16]", r"model\.channels=\[16\]: must be a list of at least two"),
    ("augment.probability=2", r"augment\.probability=2\.0"),
    ("perturbation.fraction=1", r"perturbation\.fraction=1\.0"),
])
def test_a_bad_value_is_refused_naming_the_key(override, message):
    check_config(_compose(), "train_perception")
    with pytest.raises(ConfigError, match=message):
        check_config(_compose(override), "train_perception")


@pytest.mark.slow
def test_a_killed_run_resumes_to_the_same_net_and_a_finished_one_stays(tiny_run, tmp_path):
    shutil.copytree(tiny_run / "frames", tmp_path / "frames")  # the same frames, reused
    last = tmp_path / "checkpoints" / "last.pt"
    kill_when([sys.executable, "recipes/train_perception.py", *TINY,
               f"hydra.run.dir={tmp_path}"], last.exists, "checkpoint")
    assert not (tmp_path / "checkpoints" / "perception.pt").exists()
    summary = _train_here(tmp_path)
    assert summary["steps"] == 40 and 0 < summary["steps_this_run"] < 40
    straight, _ = load_perception(tiny_run / "checkpoints" / "perception.pt")
    resumed, _ = load_perception(tmp_path / "checkpoints" / "perception.pt")
    for name, tensor in straight.state_dict().items():
        assert torch.equal(tensor, resumed.state_dict()[name]), name
    iou = (tmp_path / "iou.json").read_text()
    assert _train_here(tmp_path)["steps_this_run"] == 0  # finished: nothing trained again
    assert (tmp_path / "iou.json").read_text() == iou
