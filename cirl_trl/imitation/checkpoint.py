"""Imitation checkpoints: the actor's weights with the config that rebuilds it.

A checkpoint is a plain dict of tensors and Python values saved with ``torch.save`` and
read back with ``weights_only=True``, so loading one never runs code. It carries the
SHA-256 of its contents, checked on every load: torch's zip format does not notice a
flipped byte inside a tensor, this does. It records the
model config (``BranchedActorNet.config``) and the image preprocessing the actor was
trained with, so the RL stage and the benchmark rebuild the same actor from the file.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torchrl.envs import ToTensorImage, Transform

from cirl_trl.files import atomic_path
from cirl_trl.models import BranchedActorNet, build_actor
from cirl_trl.transforms import CropResize

CHECKPOINT_KIND = "cirl_trl/imitation-actor"
CHECKPOINT_VERSION = 2
READABLE_VERSIONS = (1, 2)  # version 1: the same contents, written without a checksum


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, with the file and what is wrong."""


def _digest(value: Any, sha: Any) -> None:
    """Feed ``value`` to ``sha`` in a canonical order: dict keys sorted, tensors as bytes."""
    if isinstance(value, torch.Tensor):
        tensor = value.detach().cpu().contiguous().reshape(-1)
        sha.update(f"tensor {tensor.dtype} {tuple(value.shape)}".encode())
        sha.update(tensor.view(torch.uint8).numpy().tobytes())
    elif isinstance(value, Mapping):
        sha.update(f"dict {len(value)}".encode())
        for key in sorted(value, key=str):
            sha.update(repr(key).encode())
            _digest(value[key], sha)
    elif isinstance(value, (list, tuple)):
        sha.update(f"{type(value).__name__} {len(value)}".encode())
        for item in value:
            _digest(item, sha)
    else:
        sha.update(repr(value).encode())


def checksum(payload: Mapping[str, Any]) -> str:
    """The SHA-256 of a checkpoint's contents (without its own ``sha256`` entry)."""
    sha = hashlib.sha256()
    _digest({k: v for k, v in payload.items() if k != "sha256"}, sha)
    return sha.hexdigest()


def save_checkpoint(path: str | Path, payload: Mapping[str, Any],
                    kind: str = CHECKPOINT_KIND) -> Path:
    """Write ``payload`` atomically (a temporary file, then a rename), stamped ``kind`` and
    its checksum; a failed write (a full disk) leaves the previous file as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stamped = {"kind": kind, "version": CHECKPOINT_VERSION, **payload}
    try:
        with atomic_path(path) as tmp:
            torch.save({**stamped, "sha256": checksum(stamped)}, tmp)
    except (OSError, RuntimeError) as err:  # torch's writer reports a full disk as either
        reason = str(err).splitlines()[0]
        raise CheckpointError(f"cannot write {path} ({reason}); the previous {path.name}, "
                              "if any, is intact") from err
    return path


def read_checkpoint(path: str | Path, kind: str = CHECKPOINT_KIND) -> dict[str, Any]:
    """The checkpoint of ``kind`` at ``path``, loaded without executing code, and checked."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds for a damaged or unsafe file
        raise CheckpointError(f"checkpoint {path} cannot be read safely (weights only): "
                              f"{str(err).splitlines()[0]}") from err
    if not isinstance(payload, dict) or payload.get("kind") != kind:
        found = payload.get("kind") if isinstance(payload, dict) else None
        raise CheckpointError(f"{path} is not a {kind} checkpoint (it holds {found!r})")
    if payload.get("version") not in READABLE_VERSIONS:
        raise CheckpointError(f"{path}: checkpoint version {payload.get('version')!r}, this "
                              f"code reads {', '.join(map(str, READABLE_VERSIONS))}")
    if payload["version"] >= 2 and payload.get("sha256") != checksum(payload):
        raise CheckpointError(f"{path} is damaged: its contents do not match the checksum it "
                              "was written with")
    payload.pop("sha256", None)
    return payload


def load_actor(path: str | Path, model_config: Mapping[str, Any] | None = None
               ) -> tuple[BranchedActorNet, dict[str, Any]]:
    """The actor stored at ``path`` (in eval mode) and the checkpoint's other entries.

    With ``model_config``, the file must hold that architecture: a checkpoint of another
    one is an error naming the file and the first difference.
    """
    payload = read_checkpoint(path)
    stored = payload["model_config"]
    if model_config is not None:
        wanted = {k: v for k, v in dict(model_config).items() if k != "_target_"}
        wanted = build_actor(wanted).config
        for key in sorted(set(stored) | set(wanted)):
            if stored.get(key) != wanted.get(key):
                raise CheckpointError(
                    f"{path} holds another architecture: {key}={stored.get(key)!r} in the "
                    f"file, {wanted.get(key)!r} asked for")
    net = build_actor(stored)
    try:
        net.load_state_dict(payload["state_dict"])
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit the stored architecture: {err}"
                              ) from err
    net.eval()
    return net, payload


_PREPROCESS_FIELDS = ("top", "left", "height", "width", "out_size")


def describe_transform(transform: Transform | None) -> dict[str, Any] | None:
    """An image transform's settings as plain values, recorded in a checkpoint."""
    if transform is None:
        return None
    return {"class": type(transform).__name__,
            **{k: getattr(transform, k) for k in _PREPROCESS_FIELDS if hasattr(transform, k)}}


def preprocess_transforms(payload: Mapping[str, Any]) -> list[Transform] | None:
    """The image transforms recorded in a checkpoint (``None`` where it records none)."""
    recorded = payload.get("preprocess")
    if recorded is None:
        return None
    transforms: list[Transform] = []
    for name, entry in recorded.items():
        if entry is None:
            continue
        if entry["class"] == "ToTensorImage":
            transforms.append(ToTensorImage(in_keys=["image"]))
        elif entry["class"] == "CropResize":
            out = entry.get("out_size") or (None, None)
            transforms.append(CropResize(entry["top"], entry["left"], entry["height"],
                                         entry["width"], out[0], out[1]))
        else:
            raise CheckpointError(f"checkpoint preprocess {name!r}: unknown transform "
                                  f"{entry['class']!r}; known: ToTensorImage, CropResize")
    return transforms
