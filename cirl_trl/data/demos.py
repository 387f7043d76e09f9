"""The demonstration data set: expert transitions in a memory-mapped TensorDict on disk.

Layout of a data set directory::

    manifest.json    format version, frames written, capacity, counts, key layout
    frames/          a memory-mapped TensorDict of ``capacity`` frames (tensordict's memmap)

Frames are torchrl transitions, flattened over envs and time: the observation (``image``
uint8 H x W x 3, ``speed``, ``command``, the condition ids), the executed ``action``, the
expert's ``expert_action`` (the label), ``perturbed``, ``episode`` and ``step_count``, and
``next`` with the reward, its terms, the done flags and the measurements. The next image
is not stored (it would double the size): it is the image of the frame of the same
``episode`` with ``step_count + 1``.

Only the first ``manifest["frames"]`` frames are data. The manifest is rewritten
atomically after every append, so a collection killed at any moment leaves a readable data
set of the frames appended so far, and a rerun resumes after them. The frame files are
allocated on disk in full when created or grown, so a disk that is too small fails then,
not part-way; a manifest that cannot be written (a full disk) leaves the previous one, and
the data set holds the frames of the last complete append. A finished collection seals the
data set with the SHA-256 of every file, checked by ``load_demos``; an append unseals it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from cirl_trl.envs.commands import COMMAND_NAMES
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.town_env import POLICY_HZ
from cirl_trl.envs.towns import TOWN_NAMES
from cirl_trl.envs.weathers import WEATHERS
from cirl_trl.errors import DatasetError
from cirl_trl.files import atomic_write_text

FORMAT_VERSION = 2
MANIFEST = "manifest.json"
FRAMES = "frames"


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    try:
        atomic_write_text(path, json.dumps(data, indent=2))
    except OSError as err:
        raise DatasetError(f"cannot write {path} ({err}): the data set keeps the frames of "
                           "its last complete write") from err


def _allocate(layout: TensorDictBase, frames_dir: Path) -> TensorDictBase:
    """Memmap files for ``layout`` under ``frames_dir``, their blocks allocated on disk now:
    a memmap written past a full disk would kill the process (SIGBUS) instead of raising.
    On failure the directory is removed and DatasetError names the file."""
    try:
        frames = layout.memmap_like(prefix=frames_dir)
        for file in sorted(frames_dir.rglob("*.memmap")):
            fd = os.open(file, os.O_RDWR)
            try:
                os.posix_fallocate(fd, 0, file.stat().st_size)
            finally:
                os.close(fd)
    except (OSError, RuntimeError) as err:  # tensordict reports a failed resize as either
        shutil.rmtree(frames_dir, ignore_errors=True)
        reason = str(err).splitlines()[0]
        raise DatasetError(f"cannot allocate {layout.shape[0]} frames in {frames_dir} "
                           f"({reason}): the disk is full or the files are too large") from err
    return frames


def file_sha256(file: str | Path) -> str:
    """The SHA-256 of a file's bytes."""
    sha = hashlib.sha256()
    with Path(file).open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 24), b""):
            sha.update(block)
    return sha.hexdigest()


def _counts(frames: TensorDictBase) -> dict[str, dict[str, int]]:
    def by(key: str, names: list[str] | tuple[str, ...], ids: list[int] | None = None
           ) -> dict[str, int]:
        values = frames.get(key).reshape(-1).long()
        ids = list(range(len(names))) if ids is None else ids
        return {name: int((values == i).sum()) for name, i in zip(names, ids, strict=True)}

    return {
        "command": by("command", COMMAND_NAMES),
        "weather": by("weather_id", list(WEATHERS.values()), list(WEATHERS)),
        "task": by("task_id", TASK_NAMES),
        "town": by("town_id", TOWN_NAMES),
    }


def _add_counts(total: dict, more: dict) -> dict:
    return {group: {k: total.get(group, {}).get(k, 0) + v for k, v in values.items()}
            for group, values in more.items()}


class DemoWriter:
    """Appends frames to a data set at ``path``, creating, resuming or growing it.

    Args:
        path: the data set directory.
        capacity: frames the data set should hold; an existing smaller one is grown
            (copied into a larger memmap, then swapped in), never shrunk.
    """

    def __init__(self, path: str | Path, capacity: int) -> None:
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity={capacity!r} must be a positive number of frames")
        self.path = Path(path)
        self.capacity = capacity
        self.frames_td: TensorDictBase | None = None
        self.manifest: dict[str, Any] = {}
        if (self.path / MANIFEST).exists():
            self.manifest = read_manifest(self.path)
            self.frames_td = _open_frames(self.path, self.manifest)
            if capacity > self.manifest["capacity"]:
                self._grow(capacity)
            self.capacity = self.manifest["capacity"]
        elif self.path.exists() and any(self.path.iterdir()):
            raise DatasetError(f"{self.path} exists, is not empty and has no {MANIFEST}: "
                               "not a data set; nothing was written there")
        shutil.rmtree(self.path / (FRAMES + ".new"), ignore_errors=True)  # a killed growth

    @property
    def frames(self) -> int:
        return int(self.manifest.get("frames", 0))

    @property
    def episodes(self) -> int:
        return int(self.manifest.get("episodes", 0))

    def _create(self, example: TensorDictBase) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        self.frames_td = _allocate(example[0].expand(self.capacity), self.path / FRAMES)
        self.manifest = {
            "format_version": FORMAT_VERSION, "frames": 0, "capacity": self.capacity,
            "file_bytes": _file_sizes(self.path / FRAMES),
            "episodes": 0, "perturbed_frames": 0,
            "image_shape": list(example.get("image").shape[-3:]),
            "keys": sorted(str(k) for k in example.keys(True, True)),
            "counts": {}, "hours": 0.0,
        }
        _write_json(self.path / MANIFEST, self.manifest)

    def _grow(self, capacity: int) -> None:
        """Copy the frames into a larger memmap, then swap it in atomically."""
        new_dir = self.path / (FRAMES + ".new")
        shutil.rmtree(new_dir, ignore_errors=True)
        shutil.rmtree(self.path / (FRAMES + ".old"), ignore_errors=True)
        bigger = _allocate(self.frames_td[0].expand(capacity), new_dir)  # or the set stays
        chunk = 4096
        for start in range(0, self.frames, chunk):
            stop = min(start + chunk, self.frames)
            bigger[start:stop] = self.frames_td[start:stop]
        old_dir = self.path / (FRAMES + ".old")
        os.replace(self.path / FRAMES, old_dir)
        os.replace(new_dir, self.path / FRAMES)
        self.manifest = {**self.manifest, "capacity": capacity,
                         "file_bytes": _file_sizes(self.path / FRAMES)}
        _write_json(self.path / MANIFEST, self.manifest)
        shutil.rmtree(old_dir, ignore_errors=True)
        self.frames_td = _open_frames(self.path, self.manifest)

    def append(self, batch: TensorDictBase, up_to: int | None = None) -> int:
        """Write ``batch`` (any batch shape) after the frames already there, until the
        data set holds ``up_to`` frames (default: its capacity); the number written."""
        batch = batch.reshape(-1)
        if self.frames_td is None:
            self._create(batch)
        limit = self.capacity if up_to is None else min(up_to, self.capacity)
        n = min(batch.shape[0], limit - self.frames)
        if n <= 0:
            return 0
        batch = batch[:n]
        start = self.frames
        self.frames_td[start:start + n] = batch.select(*self.frames_td.keys(True, True))
        finished = int(batch.get(("next", "done")).sum())
        self.manifest = {
            **self.manifest,
            "frames": start + n,
            "episodes": self.episodes + finished,
            "perturbed_frames": self.manifest["perturbed_frames"] + int(
                batch.get("perturbed").sum()),
            "counts": _add_counts(self.manifest["counts"], _counts(batch)),
            "hours": round((start + n) / POLICY_HZ / 3600, 4),
            "sha256": None,
        }
        _write_json(self.path / MANIFEST, self.manifest)
        return n

    def seal(self) -> dict[str, Any]:
        """Record the SHA-256 of every frame file (a finished collection); the manifest."""
        if self.frames_td is not None:
            frames_dir = self.path / FRAMES
            self.manifest = {**self.manifest, "sha256": {
                name: file_sha256(frames_dir / name) for name in self.manifest["file_bytes"]}}
            _write_json(self.path / MANIFEST, self.manifest)
        return self.manifest

    def next_episode_id(self) -> int:
        """An episode id above every id written so far, for a resumed collection."""
        if not self.frames:
            return 0
        return int(self.frames_td.get("episode")[: self.frames].max()) + 1


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of the data set at ``path``, checked."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"data set {path} does not exist")
    file = path / MANIFEST
    if not file.exists():
        raise DatasetError(f"{path} is not a data set: {MANIFEST} is missing")
    try:
        manifest = json.loads(file.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(f"{file} is not valid JSON ({err})") from err
    if manifest.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{file}: format_version {manifest.get('format_version')!r}, "
                           f"this code reads {FORMAT_VERSION}")
    return manifest


def _file_sizes(frames_dir: Path) -> dict[str, int]:
    """Bytes of every memmap file under ``frames_dir``, by path relative to it."""
    return {str(f.relative_to(frames_dir)): f.stat().st_size
            for f in sorted(frames_dir.rglob("*.memmap"))}


def _recover_growth(path: Path) -> None:
    """Finish or undo a growth that a kill interrupted between its two renames."""
    old_dir, frames_dir = path / (FRAMES + ".old"), path / FRAMES
    if old_dir.exists() and not frames_dir.exists():
        os.replace(old_dir, frames_dir)  # the manifest still describes the old frames
    shutil.rmtree(old_dir, ignore_errors=True)


def _open_frames(path: Path, manifest: Mapping[str, Any]) -> TensorDictBase:
    _recover_growth(path)
    frames_dir = path / FRAMES
    if not frames_dir.exists():
        raise DatasetError(f"{frames_dir} is missing")
    # sizes first: loading a memmap grows a truncated file back, hiding the damage
    for name, size in manifest["file_bytes"].items():
        file = frames_dir / name
        if not file.exists():
            raise DatasetError(f"{file} is missing")
        if file.stat().st_size != size:
            raise DatasetError(f"{file} is truncated or damaged: {file.stat().st_size} bytes, "
                               f"{size} expected")
    try:
        frames = TensorDict.load_memmap(frames_dir)
    except (OSError, RuntimeError, ValueError, KeyError) as err:
        raise DatasetError(f"{frames_dir} cannot be read: {err}") from err
    if frames.shape[0] != manifest["capacity"]:
        raise DatasetError(f"{frames_dir} holds {frames.shape[0]} frames, the manifest says "
                           f"{manifest['capacity']}")
    return frames


def verify(path: str | Path, manifest: Mapping[str, Any]) -> bool:
    """Check a sealed data set's files against their SHA-256; False where it is unsealed
    (a collection still going or stopped), DatasetError naming a file that differs."""
    sealed = manifest.get("sha256")
    if not sealed:
        return False
    for name, digest in sealed.items():
        file = Path(path) / FRAMES / name
        if file_sha256(file) != digest:
            raise DatasetError(f"{file} is corrupted: its SHA-256 differs from the one the "
                               f"collection sealed it with")
    return True


def load_demos(path: str | Path) -> tuple[TensorDictBase, dict[str, Any]]:
    """The frames (memory-mapped, only those written) and the manifest of a data set,
    its files checked against their sizes and (a sealed data set) their SHA-256."""
    manifest = read_manifest(path)
    if manifest["frames"] == 0:
        raise DatasetError(f"data set {path} is empty: no frame was written")
    frames = _open_frames(Path(path), manifest)
    verify(path, manifest)
    return frames[: manifest["frames"]], manifest


def episode_split(frames: TensorDictBase, validation_fraction: float, seed: int = 0
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Frame indices of a training and a validation split, by whole episodes."""
    if not 0.0 <= validation_fraction < 1.0:
        raise ValueError(f"validation_fraction={validation_fraction} must be in [0, 1)")
    episodes = frames.get("episode").reshape(-1)
    ids = torch.unique(episodes)
    rng = np.random.default_rng(seed)
    n_val = round(len(ids) * validation_fraction)
    if validation_fraction > 0 and n_val == 0 and len(ids) > 1:
        n_val = 1
    val_ids = torch.as_tensor(rng.choice(ids.numpy(), n_val, replace=False))
    is_val = torch.isin(episodes, val_ids)
    return torch.nonzero(~is_val).squeeze(-1), torch.nonzero(is_val).squeeze(-1)
