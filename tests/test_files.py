"""Atomic writes: a write that fails part-way leaves the previous file, on real files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from cirl_trl.checkpoints import read_checkpoint, save_checkpoint
from cirl_trl.errors import CheckpointError
from cirl_trl.files import atomic_path, atomic_write_text
from cirl_trl.reinforcement.stage import StageProgress


class Unpicklable:
    """Fails while torch.save serialises it, after part of the file is written."""

    def __reduce__(self):
        raise RuntimeError("cannot serialise this")


def test_a_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.json"
    atomic_write_text(path, "old")
    atomic_write_text(path, "new")
    assert path.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_a_write_that_raises_part_way_keeps_the_previous_file(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("previous")
    with pytest.raises(RuntimeError, match="part-way"), atomic_path(path) as tmp:
        tmp.write_text("half of the new")
        raise RuntimeError("part-way")
    assert path.read_text() == "previous"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_a_checkpoint_that_fails_to_serialise_keeps_the_previous_checkpoint(tmp_path):
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"w": torch.ones(3)})
    before = path.read_bytes()
    with pytest.raises(CheckpointError, match=r"cannot write .*last\.pt.*is intact"):
        save_checkpoint(path, {"w": torch.zeros(1000), "bad": Unpicklable()})
    assert path.read_bytes() == before
    assert torch.equal(read_checkpoint(path)["w"], torch.ones(3))
    assert not path.with_name("last.pt.tmp").exists()


def test_an_eval_json_write_cut_short_keeps_the_previous_summary(tmp_path, monkeypatch):
    run = StageProgress()
    run.write_summary(tmp_path, "cirl", town=True)
    before = (tmp_path / "eval.json").read_text()
    write_text = Path.write_text

    def disk_full(self, text, *args, **kwargs):  # half the text reaches the disk
        write_text(self, text[: len(text) // 2], *args, **kwargs)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", disk_full)
    run.history.append({"frames": 1000, "eval/success_rate": 0.5})
    with pytest.raises(OSError, match="No space"):
        run.write_summary(tmp_path, "cirl", town=True)
    monkeypatch.undo()
    assert (tmp_path / "eval.json").read_text() == before
    assert json.loads(before)["value"] is None
    assert not (tmp_path / "eval.json.tmp").exists()


def test_a_directory_replaces_the_previous_directory_whole(tmp_path):
    path = tmp_path / "replay_10"
    with atomic_path(path) as tmp:
        tmp.mkdir()
        (tmp / "old").write_text("1")
    with atomic_path(path) as tmp:
        tmp.mkdir()
        (tmp / "new").write_text("2")
    assert [p.name for p in path.iterdir()] == ["new"]
    with pytest.raises(OSError), atomic_path(path) as tmp:
        tmp.mkdir()
        (tmp / "half").write_text("3")
        raise OSError("disk full")
    assert [p.name for p in path.iterdir()] == ["new"]
    assert not path.with_name("replay_10.tmp").exists()
