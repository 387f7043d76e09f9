"""Shipped policies: checkpoints committed with the package, scored by a short name.

``policy=il`` (or ``cirl``, ``mp``) on ``recipes/evaluate.py`` finds the file in
``cirl_trl/benchmark/shipped/``, checks it against the SHA-256 that ``manifest.json``
records for it, and loads it as any other checkpoint. The manifest also says where each
file came from (the command, the commit, its probe score), so a fresh clone can reproduce
the README's figures without training.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from cirl_trl.data.demos import file_sha256
from cirl_trl.errors import CheckpointError
from cirl_trl.files import atomic_path, atomic_write_text

SHIPPED_DIR = Path(__file__).with_name("shipped")
MANIFEST = "manifest.json"


def shipped_manifest(directory: Path = SHIPPED_DIR) -> dict[str, dict[str, Any]]:
    """Name -> entry (``file``, ``sha256``, ``bytes`` and the provenance fields)."""
    path = directory / MANIFEST
    return json.loads(path.read_text()) if path.is_file() else {}


def shipped_checkpoint(name: str, directory: Path = SHIPPED_DIR) -> Path:
    """The verified file of the shipped policy ``name``; CheckpointError if it fails."""
    manifest = shipped_manifest(directory)
    if name not in manifest:
        raise CheckpointError(f"no shipped policy {name!r}; shipped: "
                              f"{', '.join(sorted(manifest)) or 'none'}")
    entry = manifest[name]
    path = directory / entry["file"]
    if not path.is_file():
        raise CheckpointError(f"shipped policy {name!r}: {path} is missing")
    digest = file_sha256(path)
    if digest != entry["sha256"]:
        raise CheckpointError(f"shipped policy {name!r}: {path} has SHA-256 {digest}, the "
                              f"manifest records {entry['sha256']}: the file is damaged")
    return path


def ship_checkpoint(name: str, checkpoint: str | Path, directory: Path = SHIPPED_DIR,
                    **provenance: Any) -> dict[str, Any]:
    """Copy ``checkpoint`` in as the shipped policy ``name`` and record it in the manifest.

    ``provenance``: what the README cites beside it (``command``, ``commit``, ``probe``...).
    """
    source = Path(checkpoint)
    if not source.is_file():
        raise FileNotFoundError(f"checkpoint={source}: no such file")
    if not name.isidentifier():
        raise ValueError(f"shipped policy name={name!r} must be a word (letters, digits, _)")
    directory.mkdir(parents=True, exist_ok=True)
    target = directory / f"{name}.pt"
    with atomic_path(target) as tmp:
        shutil.copyfile(source, tmp)
    manifest = shipped_manifest(directory)
    manifest[name] = {"file": target.name, "sha256": file_sha256(target),
                      "bytes": target.stat().st_size, **provenance}
    atomic_write_text(directory / MANIFEST, json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest[name]


__all__ = ["SHIPPED_DIR", "ship_checkpoint", "shipped_checkpoint", "shipped_manifest"]
