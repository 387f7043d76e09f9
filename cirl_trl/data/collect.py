"""Collect demonstrations: the privileged autopilot drives random routes of the training
town under the training weathers, with noise injection, on every core.

torchrl's ``MultiSyncCollector`` runs one process per worker, each stepping a batch of
``ExpertTownEnv`` towns; the collection policy is ``SteeringPerturbation`` over the
expert's action, then ``StopPerturbation``'s induced stops. Batches are appended to a
``DemoWriter`` as they come, so a collection can be stopped at any time and resumed or
extended by running it again.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, InitTracker, StepCounter, TransformedEnv
from tqdm import tqdm

from cirl_trl.data.demos import DemoWriter
from cirl_trl.envs.town_env import POLICY_HZ
from cirl_trl.expert.env import ExpertTownEnv
from cirl_trl.expert.noise import SteeringPerturbation, StopPerturbation
from cirl_trl.transforms import CIRLReward

NOT_STORED = (("next", "image"), "expert_draws", ("next", "expert_draws"),
              ("next", "expert_action"), "collector")
"""Entries left out of the data set: the next image is the next frame's, the rest is
collection machinery."""

logger = logging.getLogger(__name__)


def frames_for(frames: int | None, hours: float | None) -> int:
    """The data set size in frames, given as frames or as hours of driving at 10 fps."""
    if (frames is None) == (hours is None):
        raise ValueError(f"give the size as frames or as hours, not both or neither "
                         f"(frames={frames!r}, hours={hours!r})")
    total = frames if frames is not None else round(hours * 3600 * POLICY_HZ)
    if not isinstance(total, int) or total < 1:
        raise ValueError(f"data set size must be at least one frame, got {total!r}")
    return total


def make_collection_env(config: Mapping[str, Any], num_envs: int,
                        variations: Sequence[Mapping[str, Any]], offset: int = 0
                        ) -> TransformedEnv:
    """A batch of expert-driven towns; env ``k`` takes ``variations[(offset + k) % n]``."""
    rotated = [variations[(offset + k) % len(variations)] for k in range(num_envs)]
    base = ExpertTownEnv(config, num_envs=num_envs, variations=rotated)
    return TransformedEnv(base, Compose(InitTracker(), StepCounter(), CIRLReward()))


def collect_demos(path: str | Path, frames: int, config: Mapping[str, Any],
                  variations: Sequence[Mapping[str, Any]], perturbation: Mapping[str, Any],
                  stops: Mapping[str, Any] | None = None, workers: int = 2,
                  envs_per_worker: int = 4, steps_per_batch: int = 50, seed: int = 0,
                  progress: bool = True) -> dict[str, Any]:
    """Drive until the data set at ``path`` holds ``frames`` frames; its manifest.

    ``perturbation`` and ``stops`` are ``SteeringPerturbation``'s and ``StopPerturbation``'s
    settings (``stops`` None: no induced stops)."""
    if workers < 1 or envs_per_worker < 1 or steps_per_batch < 1:
        raise ValueError(f"workers={workers}, envs_per_worker={envs_per_worker} and "
                         f"steps_per_batch={steps_per_batch} must all be >= 1")
    if len(variations) > workers * envs_per_worker:
        # town k drives variation k for the whole collection: the rest would never be driven
        raise ValueError(f"{len(variations)} variations (tasks x weathers) need as many towns; "
                         f"workers={workers} x envs_per_worker={envs_per_worker} give "
                         f"{workers * envs_per_worker}: raise collection.envs_per_worker")
    writer = DemoWriter(path, frames)
    target = max(frames, writer.frames)  # a larger data set is kept whole, never cut
    remaining = target - writer.frames
    logger.info("collecting %d frames into %s: workers=%d x envs_per_worker=%d, %d variations, "
                "seed=%d", target, path, workers, envs_per_worker, len(variations), seed)
    if remaining <= 0:
        logger.info("%s already holds %d frames: nothing to collect", path, writer.frames)
        return writer.manifest if writer.manifest.get("sha256") else writer.seal()
    if writer.frames:
        logger.info("resumed: %s holds %d frames of %d episodes, %d to go", path,
                    writer.frames, writer.episodes, remaining)
    policy = TensorDictSequential(SteeringPerturbation(**perturbation),
                                  StopPerturbation(**(stops or {"every_s": 0.0})))
    make_env = [functools.partial(make_collection_env, dict(config), envs_per_worker,
                                  list(variations), w * envs_per_worker)
                for w in range(workers)]
    batch_frames = workers * envs_per_worker * steps_per_batch
    kwargs = {"frames_per_batch": batch_frames,
              "total_frames": -(-remaining // batch_frames) * batch_frames}
    collector = (Collector(make_env[0], policy, **kwargs) if workers == 1
                 else MultiSyncCollector(make_env, policy, **kwargs))
    # a resumed collection drives new episodes, not the ones already on disk
    collector.set_seed(seed + writer.frames)
    collector.reset()  # the seeds take effect at a reset
    episode_ids = EpisodeIds(writer.next_episode_id())
    bar = tqdm(total=target, initial=writer.frames, unit="frame",
               desc="collecting demonstrations", disable=not progress)
    try:
        for batch in collector:
            bar.update(writer.append(_frames(batch, episode_ids), up_to=target))
            logger.info("%d of %d frames written (%d episodes finished)", writer.frames,
                        target, writer.episodes)
            if writer.frames >= target:
                break
    finally:
        bar.close()
        collector.shutdown()
    manifest = writer.seal()
    logger.info("collection finished: %s holds %d frames of %d episodes (%.2f h), sealed",
                path, manifest["frames"], manifest["episodes"], manifest["hours"])
    return manifest


class EpisodeIds:
    """Episode ids from ``first`` up, in the order the episodes begin: by batch, then step,
    then town. torchrl's trajectory ids count episodes as the workers begin them, so two
    begun in the same step by two workers took each other's ids from run to run."""

    def __init__(self, first: int) -> None:
        self.next = first
        self.ids: dict[int, int] = {}

    def __call__(self, traj_ids: torch.Tensor) -> torch.Tensor:
        """The episode id of each frame of a batch's ``(..., steps)`` trajectory ids."""
        by_step = traj_ids.reshape(-1, traj_ids.shape[-1]).T.reshape(-1).tolist()
        for traj in by_step:
            if traj not in self.ids:
                self.ids[traj] = self.next
                self.next += 1
        return torch.tensor([self.ids[t] for t in traj_ids.reshape(-1).tolist()],
                            dtype=torch.int64).reshape(traj_ids.shape)


def _frames(batch: TensorDictBase, episode_ids: EpisodeIds) -> TensorDictBase:
    """The stored form of a collector batch: flat frames with an ``episode`` id."""
    episode = episode_ids(batch.get(("collector", "traj_ids")))
    frames = batch.exclude(*NOT_STORED)
    frames.set("episode", episode)
    return frames.reshape(-1)
