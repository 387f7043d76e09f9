"""Atomic writes: the new contents go to a temporary file beside the target, then a rename.

A rename within a directory is atomic, so a kill or a full disk at any moment leaves the
previous file (or nothing) or the new one, never half a file: resume, ``load_demos`` and the
pipeline's stage records always read a whole file. This module imports nothing from
``cirl_trl``, so every layer can use it.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (``<name>.tmp``) for the block to write, a file or a
    directory. It replaces ``path`` when the block ends; when the block raises, it is
    removed and ``path`` is left as it was. A directory replaces a directory whole."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    _remove(tmp)  # a stale one from a killed write
    try:
        yield tmp
        if tmp.is_dir():
            # os.replace cannot rename onto a directory that has files in it
            shutil.rmtree(path, ignore_errors=True)
        os.replace(tmp, path)
    except BaseException:
        _remove(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (see ``atomic_path``)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


__all__ = ["atomic_path", "atomic_write_text"]
