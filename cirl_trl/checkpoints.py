"""Checkpoints: plain dicts of tensors and Python values, stamped with their kind, checked.

A checkpoint is saved with ``torch.save`` and read back with ``weights_only=True``, so
loading one never runs code. It carries the SHA-256 of its contents, checked on every load:
torch's zip format does not notice a flipped byte inside a tensor, this does. Its ``kind``
says what it holds, so a file of another kind is an error naming both: the branched actor
(``CHECKPOINT_KIND``: imitation's ``best.pt``, the RL stages' ``actor.pt``; read back by
``models.checkpoint``), the RL stages' resume states and the perception network. Every
stage writes its checkpoints through here, so this module sits below them all and imports
only ``files`` and ``errors``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from cirl_trl.errors import CheckpointError
from cirl_trl.files import atomic_path

CHECKPOINT_KIND = "cirl_trl/imitation-actor"
CHECKPOINT_VERSION = 2
READABLE_VERSIONS = (1, 2)  # version 1: the same contents, written without a checksum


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
