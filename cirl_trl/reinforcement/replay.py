"""Replay for the DDPG stage, and the demonstration replay of the DDPGfD ablation.

The replay buffer itself is torchrl's, composed by ``conf/rl/ddpg.yaml`` from torchrl's
config nodes. Demo replay (``+ablation=demo_replay``, the paper's "CIRL w/ add replay")
fills the first slots of the buffer with the demonstration transitions, keeps them for the
whole run (``DemoKeepingWriter`` writes the agent's transitions round robin over the other
slots only), and samples both with prioritised replay, a demonstration's priority raised by
a bonus as DDPGfD does (``ProportionalSampler``: torchrl's ``PrioritizedSampler`` keeps its
sum tree in torchrl's C++ extension, which does not load beside the torch 2.13 CPU build).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data.replay_buffers import LazyTensorStorage, RoundRobinWriter, Sampler, Storage
from torchrl.envs import Transform

from cirl_trl.data import load_demos

DEMO_KEY = "demo"
"""Bool entry of every stored transition: True for a demonstration."""
OUTCOME_KEYS = ("reward", "done", "terminated")
"""Entries of ``"next"`` that belong to the transition itself, not to the next frame."""


class GatherTensorStorage(LazyTensorStorage):
    """torchrl's ``LazyTensorStorage``, reading a sampled batch (a 1-D tensor of indices
    into the filled part) with one ``index_select`` per entry instead of torchrl's slice of
    the filled part and then tensordict index: a replay sample of 256 in 0.63 ms against
    1.18 (BENCHMARKS.md). Any other index, or storage that is not a plain tensordict of
    tensors, reads as torchrl's does."""

    def get(self, index: Any) -> Any:
        if (isinstance(index, torch.Tensor) and index.ndim == 1 and len(index)
                and index.dtype in (torch.int64, torch.int32) and self.initialized):
            low, high = torch.aminmax(index)
            if low >= 0 and high < self._len_along_dim0:
                gathered = _gathered(self._storage, index)
                if gathered is not None:
                    return gathered
        return super().get(index)


def _gathered(data: TensorDictBase, index: torch.Tensor) -> TensorDict | None:
    """``data[index]`` for a plain (nested) ``TensorDict`` of tensors, each entry by
    ``index_select``; None for anything else."""
    if type(data) is not TensorDict:
        return None
    out = {}
    for key, entry in data.items():
        out[key] = (entry.index_select(0, index) if isinstance(entry, torch.Tensor)
                    else _gathered(entry, index))
        if out[key] is None:
            return None
    # the entries are the storage's own, checked when they were written
    return TensorDict._new_unsafe(out, batch_size=torch.Size([len(index)]), device=data.device)


class DemoKeepingWriter(RoundRobinWriter):
    """Round robin over the slots after the first ``kept``: the first writes stay forever.

    Args:
        kept: the number of leading slots that are written once (the demonstrations) and
            never overwritten.
    """

    def __init__(self, kept: int = 0) -> None:
        super().__init__()
        if kept < 0:
            raise ValueError(f"kept={kept!r} must be >= 0")
        self.kept = kept
        self._written = 0

    def extend(self, data: TensorDictBase) -> torch.Tensor:
        capacity = self._storage.max_size
        if capacity <= self.kept:
            raise ValueError(f"the replay buffer holds {capacity} transitions, fewer than "
                             f"the {self.kept} demonstrations it must keep plus room for the "
                             f"agent's: raise rl.replay_buffer.storage.max_size")
        order = torch.arange(self._written, self._written + len(data))
        ring = capacity - self.kept
        index = torch.where(order < self.kept, order, self.kept + (order - self.kept) % ring)
        self._written += len(data)
        return self.write_at(index, data)

    def add(self, data: TensorDictBase) -> torch.Tensor:
        return self.extend(data.unsqueeze(0))

    def state_dict(self) -> dict:
        return {**super().state_dict(), "_written": self._written}

    def load_state_dict(self, state_dict: dict) -> None:
        super().load_state_dict(state_dict)
        self._written = state_dict["_written"]

    def dumps(self, path: str | Path) -> None:
        super().dumps(path)
        (Path(path) / "demo_keeping.json").write_text(json.dumps({"written": self._written,
                                                                  "kept": self.kept}))

    def loads(self, path: str | Path) -> None:
        super().loads(path)
        saved = json.loads((Path(path) / "demo_keeping.json").read_text())
        if saved["kept"] != self.kept:
            raise ValueError(f"{path} keeps {saved['kept']} demonstrations, this run "
                             f"{self.kept}")
        self._written = saved["written"]


class ProportionalSampler(Sampler):
    """Proportional prioritised replay (Schaul et al. 2016) in plain torch.

    P(i) = p_i^alpha / sum_j p_j^alpha; importance weights (N P(i))^-beta, scaled so the
    largest is 1, go to the loss as ``priority_weight`` (torchrl's ``DDPGLoss`` reads it).
    New transitions get the largest priority seen so far. A draw is one
    ``torch.multinomial`` over the stored priorities: O(N), about a millisecond for 300k.

    Args:
        max_capacity: the storage's size.
        alpha: how much priorities count (0: uniform).
        beta: importance-sampling correction (1: full).
        eps: added to every updated priority, so none is zero.
    """

    def __init__(self, max_capacity: int, alpha: float = 0.6, beta: float = 0.4,
                 eps: float = 1e-6) -> None:
        if max_capacity < 1 or not 0.0 <= alpha <= 1.0 or not 0.0 <= beta <= 1.0 or eps < 0:
            raise ValueError(f"max_capacity={max_capacity} must be >= 1, alpha={alpha} and "
                             f"beta={beta} in [0, 1], eps={eps} >= 0")
        self.alpha, self.beta, self.eps = alpha, beta, eps
        self._priority = torch.zeros(max_capacity)
        self._max_priority = 1.0

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        stored = self._priority[: len(storage)]
        index = torch.multinomial(stored, batch_size, replacement=True, generator=self._rng)
        probability = stored[index] / stored.sum()
        weight = (len(stored) * probability) ** -self.beta
        return index, {"priority_weight": weight / weight.max()}

    def extend(self, index: torch.Tensor) -> None:
        self._priority[torch.as_tensor(index)] = self._max_priority ** self.alpha

    def add(self, index: int) -> None:
        self.extend(torch.as_tensor([index]))

    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        self.extend(torch.as_tensor(index).reshape(-1))

    def update_priority(self, index: int | torch.Tensor, priority: float | torch.Tensor, *,
                        storage: Storage | None = None) -> None:
        priority = torch.as_tensor(priority, dtype=torch.float32).abs() + self.eps
        self._max_priority = max(self._max_priority, priority.max().item())
        self._priority[torch.as_tensor(index).reshape(-1)] = priority.reshape(-1) ** self.alpha

    @property
    def default_priority(self) -> float:
        return self._max_priority

    def state_dict(self) -> dict[str, Any]:
        return {"priority": self._priority.clone(), "max_priority": self._max_priority}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._priority = state_dict["priority"].clone()
        self._max_priority = state_dict["max_priority"]

    def _empty(self) -> None:
        self._priority.zero_()
        self._max_priority = 1.0

    def dumps(self, path: str | Path) -> None:
        Path(path).mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), Path(path) / "proportional_sampler.pt")

    def loads(self, path: str | Path) -> None:
        self.load_state_dict(torch.load(Path(path) / "proportional_sampler.pt",
                                        weights_only=True))


def demo_transitions(path: str | Path, transforms: Sequence[Transform], keys: Sequence,
                     batch_frames: int = 2048) -> TensorDictBase:
    """The demonstrations at ``path`` as replay transitions (o, a, r, o'), flagged as demos.

    The data set stores each frame once (no next image), so o' is the next frame of the
    same episode; the last frame of an episode that was cut rather than ended has no o'
    and is left out. ``transforms`` (image, crop, command one-hot, frozen encoder) turn
    stored frames into the agent's observations (a ``CIRLReward`` among them relabels each
    transition's reward); ``keys`` are the entries kept.
    """
    frames, _ = load_demos(path)
    episode = frames.get("episode").reshape(-1)
    same_episode_next = torch.zeros_like(episode, dtype=torch.bool)
    same_episode_next[:-1] = episode[1:] == episode[:-1]
    terminated = frames.get(("next", "terminated")).reshape(-1)
    usable = same_episode_next | terminated
    if not usable.any():
        raise ValueError(f"data set {path} holds no complete transition")
    outcome = [("next", k) for k in OUTCOME_KEYS]
    now_keys = [k for k in keys if not isinstance(k, tuple)]
    next_keys = [k[1] for k in keys if isinstance(k, tuple) and k not in outcome]
    observed = []
    for start in range(0, len(frames), batch_frames):
        chunk = frames[start:start + batch_frames].to_tensordict()
        for transform in transforms:
            chunk = transform(chunk)
        observed.append(chunk.select(*now_keys, *outcome))  # the images go here
    frames = torch.cat(observed)
    index = torch.nonzero(usable).squeeze(-1)
    # a terminal frame's o' is never used (the target is r alone): itself stands in
    next_index = torch.where(same_episode_next[index], index + 1, index)
    out = frames[index]
    after = frames[next_index]
    for key in next_keys:
        out.set(("next", key), after.get(key))
    out.set(DEMO_KEY, torch.ones(len(index), dtype=torch.bool))
    return out
