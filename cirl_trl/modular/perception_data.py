"""Labelled camera frames for the perception: the autopilot drives, the camera labels.

The privileged autopilot (``ExpertTownEnv``, with CIL's steering perturbations so the car
is also seen off its line) drives random routes of a town under a set of weathers, with
the tasks' traffic; every ``every_k``-th step of each env its camera image (after the
weather) and the semantic labels of the same pixels are kept. Workers are processes, each
stepping its own batch of towns, as in the demonstration collection.
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cirl_trl.data.collect import make_collection_env
from cirl_trl.errors import DatasetError
from cirl_trl.expert.noise import SteeringPerturbation
from cirl_trl.files import atomic_path
from cirl_trl.processes import worker_context

FRAME_KEYS = ("image", "labels")


def _collect_part(config: Mapping[str, Any], variations: Sequence[Mapping[str, Any]],
                  frames: int, seed: int, every_k: int, envs: int, offset: int,
                  perturbation: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """``frames`` labelled frames from one process's batch of ``envs`` towns."""
    torch.set_num_threads(1)  # one process per core
    env = make_collection_env(config, envs, variations, offset)
    policy = SteeringPerturbation(**perturbation)
    out = {k: [] for k in FRAME_KEYS}
    kept = 0
    env.set_seed(seed)
    td = env.reset()
    with torch.no_grad():
        while kept < frames:
            td, td_next = env.step_and_maybe_reset(policy(td))
            nxt = td.get("next")
            keep = (nxt.get("step_count").reshape(-1) % every_k == 0).nonzero().reshape(-1)
            keep = keep[: frames - kept]
            for key in FRAME_KEYS:
                out[key].append(nxt.get(key)[keep].numpy())
            kept += len(keep)
            td = td_next
    env.close()
    return {k: np.concatenate(v) for k, v in out.items()}


def collect_frames(town: str, weathers: Sequence[str], frames: int, seed: int = 0,
                   every_k: int = 5, tasks: Sequence[str] = ("navigation_dynamic",),
                   workers: int = 2, envs_per_worker: int = 4,
                   perturbation: Mapping[str, Any] | None = None,
                   camera: Mapping[str, Any] | None = None) -> dict[str, np.ndarray]:
    """``frames`` labelled frames of ``town``: ``{"image": (N, H, W, 3), "labels": (N, H, W)}``
    uint8, the envs cycling through every (weather, task) pair, seeded from ``seed``.

    ``perturbation``: ``SteeringPerturbation``'s settings (None: its defaults); ``camera``:
    the env's camera settings (None: the env's default camera).
    """
    if frames < 1 or every_k < 1 or workers < 1 or envs_per_worker < 1:
        raise ValueError(f"frames={frames}, every_k={every_k}, workers={workers} and "
                         f"envs_per_worker={envs_per_worker} must all be >= 1")
    config = {"town": town, "pose_index": None, "labels": True,
              **({"camera": dict(camera)} if camera else {})}
    variations = [{"weather": w, "task": t} for w, t in itertools.product(weathers, tasks)]
    workers = min(workers, frames)
    shares = [frames // workers + (w < frames % workers) for w in range(workers)]
    # worker w: seeds and variations of its own, so the parts never repeat each other
    jobs = [(config, variations, shares[w], seed + 1000 * w, every_k, envs_per_worker,
             w * envs_per_worker, dict(perturbation or {})) for w in range(workers)]
    if workers == 1:
        parts = [_collect_part(*jobs[0])]
    else:
        with ProcessPoolExecutor(workers, worker_context()) as pool:
            parts = list(pool.map(_collect_part, *zip(*jobs, strict=True)))
    return {k: np.concatenate([p[k] for p in parts]) for k in FRAME_KEYS}


def load_or_collect(path: str | Path, spec: Mapping[str, Any], workers: int = 2,
                    envs_per_worker: int = 4) -> dict[str, np.ndarray]:
    """The frames of ``spec`` (``collect_frames``'s arguments) saved at ``path`` (``.npz``),
    collected and written (atomically) first if the file is not there yet.

    A file collected with another spec is an error: its frames would not be those asked
    for; ``workers`` and ``envs_per_worker`` may change between runs (they only split the
    work), though a different split drives different episodes.
    """
    path = Path(path)
    spec = json.loads(json.dumps(dict(spec)))  # plain, comparable values
    if path.exists():
        with np.load(path) as stored:
            saved = json.loads(str(stored["spec"]))
            if saved != spec:
                diff = next(k for k in sorted(set(saved) | set(spec))
                            if saved.get(k) != spec.get(k))
                raise DatasetError(f"{path} holds other frames: {diff}={saved.get(diff)!r} "
                                  f"there, {spec.get(diff)!r} now; use a new run directory")
            return {k: stored[k] for k in FRAME_KEYS}
    start = time.perf_counter()
    frames = collect_frames(**spec, workers=workers, envs_per_worker=envs_per_worker)
    seconds = time.perf_counter() - start
    print(f"{path}: {spec['frames']} labelled frames of {spec['town']} collected in "
          f"{seconds:.1f} s ({spec['frames'] / seconds:.0f} frames/s)")
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, tmp.open("wb") as f:
        np.savez(f, spec=np.array(json.dumps(spec, sort_keys=True)), **frames)
    return frames
