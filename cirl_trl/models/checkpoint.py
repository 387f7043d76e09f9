"""The actor's checkpoint: the branched network's weights with the config that rebuilds it,
and the image preprocessing it was trained with.

Imitation writes it (``best.pt``), and so do the RL stages (``actor.pt``); the RL stage and
the benchmark rebuild the same actor from the file. ``cirl_trl.checkpoints`` writes and
reads the file, checking its kind and checksum.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from torchrl.envs import ToTensorImage, Transform

from cirl_trl.checkpoints import read_checkpoint
from cirl_trl.errors import CheckpointError
from cirl_trl.models.branched import INIT_ONLY_KEYS, BranchedActorNet, build_actor
from cirl_trl.transforms import CropResize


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
        for key in sorted((set(stored) | set(wanted)) - set(INIT_ONLY_KEYS)):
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
