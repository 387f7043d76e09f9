"""The demonstration data set for real: collected by torchrl collectors into memmap files,
reloaded, resumed, extended, killed mid-way, corrupted, split."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict, TensorDictBase

from cirl_trl.data.collect import EpisodeIds, collect_demos, frames_for
from cirl_trl.data.demos import (
    MANIFEST,
    DemoWriter,
    episode_split,
    load_demos,
    read_manifest,
)
from cirl_trl.envs.commands import COMMAND_NAMES
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.weathers import WEATHERS
from cirl_trl.errors import DatasetError

ROOT = Path(__file__).resolve().parents[1]
CONFIG = {"town": "town1"}
VARIATIONS = [{"weather": "ClearNoon", "task": "navigation"},
              {"weather": "WetNoon", "task": "navigation_dynamic"}]
SMALL = {"workers": 1, "envs_per_worker": 2, "steps_per_batch": 50, "progress": False}

def _collect(path: Path, frames: int) -> dict:
    return collect_demos(path, frames, CONFIG, variations=VARIATIONS,
                         perturbation={"fraction": 0.2}, **SMALL)


def _snapshot(frames: TensorDictBase) -> TensorDictBase:
    """An in-memory copy of memory-mapped frames."""
    return frames.clone()


def _assert_equal(a: TensorDictBase, b: TensorDictBase) -> None:
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert torch.equal(a.get(key), b.get(key)), key


def _fake_batch(n: int, episodes: int = 1, first_episode: int = 0) -> TensorDict:
    """Frames with the entries DemoWriter reads, for tests of the file handling."""
    episode = first_episode + torch.arange(n) * episodes // n
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[-1] = True
    return TensorDict({
        "image": torch.randint(0, 256, (n, 8, 12, 3), dtype=torch.uint8),
        "command": torch.arange(n) % len(COMMAND_NAMES),
        "weather_id": torch.full((n,), 1), "task_id": torch.full((n,), 2),
        "town_id": torch.zeros(n, dtype=torch.int64),
        "perturbed": torch.arange(n) % 3 == 0, "episode": episode,
        "next": {"done": done},
    }, batch_size=[n])


def _fake_dataset(path: Path, n: int = 40, episodes: int = 4) -> Path:
    writer = DemoWriter(path, n)
    assert writer.append(_fake_batch(n, episodes)) == n
    return path


# --- collection, reload --------------------------------------------------------------------

def test_round_trip(tmp_path):
    path = tmp_path / "d"
    returned = _collect(path, 600)
    frames, manifest = load_demos(path)
    again, _ = load_demos(path)
    assert returned == manifest == read_manifest(path)
    assert frames.shape == (600,) and manifest["frames"] == 600
    _assert_equal(frames, again)

    image = frames.get("image")
    assert image.dtype == torch.uint8 and image.shape == (600, 80, 96, 3)
    assert manifest["image_shape"] == [80, 96, 3]
    assert ("next", "image") not in frames.keys(True)
    for gone in ("expert_draws", ("next", "expert_draws"), ("next", "expert_action")):
        assert gone not in frames.keys(True)

    # the executed action is the label, but for the steer of perturbed frames
    action, expert, perturbed = (frames.get(k) for k in ("action", "expert_action", "perturbed"))
    assert torch.equal(action[:, 1:], expert[:, 1:])
    assert torch.equal(action[~perturbed], expert[~perturbed])
    assert torch.all(perturbed[action[:, 0] != expert[:, 0]])
    assert 0 < int(perturbed.sum()) == manifest["perturbed_frames"] < 600

    # the manifest's counts are the frames' own
    counts = manifest["counts"]
    for group in ("command", "weather", "task", "town"):
        assert sum(counts[group].values()) == 600, group
    own_commands = Counter(COMMAND_NAMES[i] for i in frames.get("command").tolist())
    own_weathers = Counter(WEATHERS[i] for i in frames.get("weather_id").tolist())
    own_tasks = Counter(TASK_NAMES[i] for i in frames.get("task_id").tolist())
    assert {k: v for k, v in counts["command"].items() if v} == dict(own_commands)
    assert {k: v for k, v in counts["weather"].items() if v} == dict(own_weathers) == {
        "ClearNoon": 300, "WetNoon": 300}
    assert {k: v for k, v in counts["task"].items() if v} == dict(own_tasks) == {
        "navigation": 300, "navigation_dynamic": 300}
    assert counts["town"]["town1"] == 600

    # within an episode (one env), the step count goes up by one from frame to frame
    episode = frames.get("episode")
    step = frames.get("step_count").reshape(-1)
    assert torch.equal(frames.get(("next", "step_count")).reshape(-1), step + 1)
    for e in torch.unique(episode).tolist():
        where = torch.nonzero(episode == e).squeeze(-1)
        assert torch.all(step[where].diff() == 1), e
        assert frames.get("weather_id")[where].unique().numel() == 1
    assert manifest["hours"] == pytest.approx(600 / 36000, abs=5e-5)  # rounded to 4 places


def test_episode_ids_count_up_in_the_order_the_episodes_begin():
    ids = EpisodeIds(first=5)
    # two towns (rows) over three steps: trajectory 10 begins at step 1 in town 1, 9 at
    # step 2 in town 0, though the collector counted it first
    assert ids(torch.tensor([[7, 7, 9], [8, 10, 10]])).tolist() == [[5, 5, 8], [6, 7, 7]]
    # the next batch goes on with the same episodes' ids
    assert ids(torch.tensor([[9, 9, 11], [10, 10, 10]])).tolist() == [[8, 8, 9], [7, 7, 7]]


def test_a_collection_numbers_its_episodes_from_zero_as_they_begin(tmp_path):
    """Two workers: whichever begins an episode first in time, the ids follow the batch,
    step and town of each episode's first frame."""
    workers, steps = 2, 50
    straight = [{"weather": "ClearNoon", "task": "straight"},
                {"weather": "WetNoon", "task": "straight"}]  # short routes: episodes end
    manifest = collect_demos(tmp_path / "d", 1200, CONFIG, variations=straight,
                             perturbation={"fraction": 0.2}, workers=workers,
                             envs_per_worker=1, steps_per_batch=steps, progress=False)
    frames, _ = load_demos(tmp_path / "d")
    episode = frames.get("episode").reshape(-1).tolist()
    begins = {}
    for i, e in enumerate(episode):  # frame i: batch, town (worker), step of the batch
        batch, within = divmod(i, workers * steps)
        town, step = divmod(within, steps)
        begins.setdefault(e, (batch, step, town))
    assert sorted(begins, key=begins.get) == list(range(len(begins)))
    assert len(begins) > workers, manifest  # some episodes ended and new ones began


def test_resume_and_extend(tmp_path):
    path = tmp_path / "d"
    _collect(path, 400)
    frames, _ = load_demos(path)
    before = _snapshot(frames)

    manifest = _collect(path, 400)  # already there: nothing to do
    frames, _ = load_demos(path)
    assert manifest["frames"] == 400 and frames.shape == (400,)
    _assert_equal(frames, before)

    manifest = _collect(path, 1000)  # grown to 1000
    frames, on_disk = load_demos(path)
    assert manifest == on_disk
    assert manifest["frames"] == manifest["capacity"] == 1000 and frames.shape == (1000,)
    _assert_equal(frames[:400], before)
    assert frames.get("episode")[400:].min() > before.get("episode").max()
    assert sorted(p.name for p in path.iterdir()) == ["frames", MANIFEST]
    assert sum(manifest["counts"]["weather"].values()) == 1000


def _frames_in_manifest(path: Path) -> int:
    try:
        return json.loads((path / MANIFEST).read_text())["frames"]
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return 0


def _recipe(path: Path, frames: int, run_dir: Path) -> list[str]:
    return [sys.executable, "recipes/collect_demos.py", f"data.path={path}",
            f"data.frames={frames}", "collection.workers=1", "collection.envs_per_worker=2",
            "collection.steps_per_batch=25", "tasks=[navigation]", "weathers=[ClearNoon,WetNoon]",
            f"hydra.run.dir={run_dir}"]


@pytest.mark.slow
def test_sigkill_leaves_a_readable_resumable_data_set(tmp_path):
    path = tmp_path / "d"
    log = tmp_path / "stderr.txt"
    with log.open("w") as err:
        proc = subprocess.Popen(_recipe(path, 5000, tmp_path / "run"), cwd=ROOT,
                                start_new_session=True, stdout=subprocess.DEVNULL, stderr=err)
    try:
        deadline = time.monotonic() + 120
        while _frames_in_manifest(path) < 200:
            assert proc.poll() is None, f"the recipe ended early: {log.read_text()[-3000:]}"
            assert time.monotonic() < deadline, "no 200 frames within 120 s"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL

    frames, manifest = load_demos(path)
    killed_at = manifest["frames"]
    assert 200 <= killed_at < 5000 and frames.shape == (killed_at,)
    before = _snapshot(frames)

    # resume to 800 frames; stop it as soon as it goes past them
    # (polled rather than subprocess.run, so that going past 800 fails at once)
    with log.open("w") as err:
        rerun = subprocess.Popen(_recipe(path, 800, tmp_path / "run2"), cwd=ROOT,
                                 start_new_session=True, stdout=subprocess.DEVNULL, stderr=err)
    try:
        deadline = time.monotonic() + 120
        while rerun.poll() is None:
            written = _frames_in_manifest(path)
            assert written <= 800, f"the rerun with data.frames=800 went on to {written} frames"
            assert time.monotonic() < deadline, "the rerun did not end within 120 s"
            time.sleep(0.05)
        assert rerun.returncode == 0, log.read_text()[-3000:]
    finally:
        if rerun.poll() is None:
            os.killpg(rerun.pid, signal.SIGKILL)
            rerun.wait()
    frames, manifest = load_demos(path)
    assert manifest["frames"] == 800 and frames.shape == (800,)
    _assert_equal(frames[:killed_at], before)


# --- bad input -----------------------------------------------------------------------------

def test_missing_path(tmp_path):
    path = tmp_path / "nothing"
    with pytest.raises(DatasetError, match=f"{re.escape(str(path))} does not exist"):
        load_demos(path)


def test_directory_without_manifest(tmp_path):
    path = tmp_path / "d"
    path.mkdir()
    with pytest.raises(DatasetError, match=f"{re.escape(str(path))}.*{MANIFEST} is missing"):
        load_demos(path)


def test_empty_data_set(tmp_path):
    path = _fake_dataset(tmp_path / "d")
    manifest = json.loads((path / MANIFEST).read_text())
    (path / MANIFEST).write_text(json.dumps({**manifest, "frames": 0}))  # killed at once
    with pytest.raises(DatasetError, match=f"{re.escape(str(path))}.*empty"):
        load_demos(path)


def test_fake_data_set_loads(tmp_path):
    """The control for the corruptions below: the intact files load."""
    path = _fake_dataset(tmp_path / "d")
    frames, manifest = load_demos(path)
    assert manifest["frames"] == 40 and manifest["counts"]["command"]["FOLLOW"] == 10
    assert frames.get("image").shape == (40, 8, 12, 3)


def test_truncated_memmap_file(tmp_path):
    path = _fake_dataset(tmp_path / "d")
    image = path / "frames" / "image.memmap"
    assert image.exists()
    size = image.stat().st_size
    os.truncate(image, size // 2)
    try:
        with pytest.raises(DatasetError, match=r"image\.memmap.*truncated"):
            load_demos(path)
    finally:
        assert image.stat().st_size == size // 2, "loading rewrote the truncated file"


def test_corrupted_manifest(tmp_path):
    path = _fake_dataset(tmp_path / "d")
    text = (path / MANIFEST).read_text()
    (path / MANIFEST).write_text(text[: len(text) // 2])
    with pytest.raises(DatasetError, match=f"{re.escape(str(path / MANIFEST))}.*not valid JSON"):
        load_demos(path)
    with pytest.raises(DatasetError, match="not valid JSON"):
        DemoWriter(path, 100)


def test_writer_refuses_a_directory_that_is_not_a_data_set(tmp_path):
    path = tmp_path / "mine"
    (path / "frames.new").mkdir(parents=True)  # even one with a name the writer uses
    (path / "notes.txt").write_text("keep me")
    (path / "frames.new" / "x.bin").write_bytes(b"\x00\x01")
    listing = sorted(p.relative_to(path) for p in path.rglob("*"))
    with pytest.raises(DatasetError, match=f"{re.escape(str(path))}.*not empty"):
        DemoWriter(path, 10)
    assert sorted(p.relative_to(path) for p in path.rglob("*")) == listing
    assert (path / "notes.txt").read_text() == "keep me"
    assert (path / "frames.new" / "x.bin").read_bytes() == b"\x00\x01"


def test_writer_rejects_a_bad_capacity(tmp_path):
    for capacity in (0, -5, 2.5):
        with pytest.raises(ValueError, match="capacity"):
            DemoWriter(tmp_path / "d", capacity)


@pytest.mark.parametrize(("frames", "hours"), [(None, None), (10, 1.0), (0, None)])
def test_frames_for_rejects(frames, hours):
    with pytest.raises(ValueError, match=f"frames={frames!r}|got {frames!r}"):
        frames_for(frames, hours)


def test_frames_for():
    assert frames_for(None, 14) == 504000
    assert frames_for(None, 0.5) == 18000
    assert frames_for(600, None) == 600


# --- episode split -------------------------------------------------------------------------

def test_episode_split(tmp_path):
    gen = torch.Generator().manual_seed(0)
    lengths = torch.randint(5, 60, (37,), generator=gen)
    episode = torch.repeat_interleave(torch.randperm(37, generator=gen) + 100, lengths)
    frames = TensorDict({"episode": episode}, batch_size=[len(episode)])
    for fraction in (0.0, 0.1, 0.25, 0.5):
        train, val = episode_split(frames, fraction, seed=3)
        assert torch.equal(torch.sort(torch.cat([train, val])).values, torch.arange(len(episode)))
        train_ids, val_ids = set(episode[train].tolist()), set(episode[val].tolist())
        assert not train_ids & val_ids
        assert len(val_ids) / 37 == pytest.approx(fraction, abs=1 / 37)
        again = episode_split(frames, fraction, seed=3)
        assert torch.equal(train, again[0]) and torch.equal(val, again[1])
    assert episode_split(frames, 0.0)[1].numel() == 0
    # on real files too
    loaded, _ = load_demos(_fake_dataset(tmp_path / "d", 40))
    train, val = episode_split(loaded, 0.5)
    assert train.numel() + val.numel() == 40


@pytest.mark.parametrize("fraction", [-0.1, 1.0, 1.5, float("nan")])
def test_episode_split_rejects_bad_fractions(fraction):
    frames = TensorDict({"episode": torch.arange(10)}, batch_size=[10])
    with pytest.raises(ValueError, match="validation_fraction"):
        episode_split(frames, fraction)


def test_growth_interrupted_between_its_renames_is_recovered(tmp_path):
    path = _fake_dataset(tmp_path / "d", n=40)
    before = _snapshot(load_demos(path)[0])
    os.replace(path / "frames", path / "frames.old")  # killed after the first rename
    frames, manifest = load_demos(path)
    _assert_equal(_snapshot(frames), before)
    assert not (path / "frames.old").exists()
    # and a growth after a stale frames.old from an earlier kill goes through
    (path / "frames.old").mkdir()
    (path / "frames.old" / "junk").write_text("x")
    writer = DemoWriter(path, manifest["capacity"] * 2)
    assert writer.capacity == manifest["capacity"] * 2 and writer.frames == 40
    _assert_equal(_snapshot(load_demos(path)[0]), before)
