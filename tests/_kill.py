"""Kill a real recipe subprocess (SIGKILL, its whole process group) once it reaches a point."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def kill_when(args: Sequence[str], ready: Callable[[], bool], what: str,
              timeout_s: float = 180.0, settle_s: float = 0.0) -> None:
    """Start ``args`` in the repository root, SIGKILL it ``settle_s`` after ``ready()``
    first holds; fails if it ends first or ``what`` does not happen within ``timeout_s``."""
    proc = subprocess.Popen(list(args), cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + timeout_s
        while not ready():
            assert proc.poll() is None, proc.stderr.read().decode()[-3000:]
            assert time.monotonic() < deadline, f"no {what} within {timeout_s:.0f} s"
            time.sleep(0.02)
        time.sleep(settle_s)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
