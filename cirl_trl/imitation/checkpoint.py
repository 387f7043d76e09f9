"""Imitation checkpoints: the actor's weights with the config that rebuilds it.

A checkpoint is a plain dict of tensors and Python values saved with ``torch.save`` and
read back with ``weights_only=True``, so loading one never runs code. It records the
model config (``BranchedActorNet.config``) and the image preprocessing the actor was
trained with, so the RL stage and the benchmark rebuild the same actor from the file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torchrl.envs import ToTensorImage, Transform

from cirl_trl.models import BranchedActorNet, build_actor
from cirl_trl.transforms import CropResize

CHECKPOINT_KIND = "cirl_trl/imitation-actor"
CHECKPOINT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, with the file and what is wrong."""


def save_checkpoint(path: str | Path, payload: Mapping[str, Any],
                    kind: str = CHECKPOINT_KIND) -> Path:
    """Write ``payload`` atomically (a temporary file, then a rename), stamped ``kind``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"kind": kind, "version": CHECKPOINT_VERSION, **payload}, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | Path, kind: str = CHECKPOINT_KIND) -> dict[str, Any]:
    """The checkpoint of ``kind`` at ``path``, loaded without executing code, and checked."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds for a damaged file
        raise CheckpointError(f"checkpoint {path} cannot be read: {err}") from err
    if not isinstance(payload, dict) or payload.get("kind") != kind:
        found = payload.get("kind") if isinstance(payload, dict) else None
        raise CheckpointError(f"{path} is not a {kind} checkpoint (it holds {found!r})")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: checkpoint version {payload.get('version')!r}, this "
                              f"code reads {CHECKPOINT_VERSION}")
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
