"""Stage 1 of CIRL, controllable imitation: the branched actor learns the expert's actions.

The loss is CIL's weighted L2 over steer, throttle and brake of the command's branch,
plus the speed head's, on frames of the demonstration data set preprocessed with the same
torchrl transforms as the env's camera (``ToTensorImage``, then the crop). Photometric
augmentation makes the actor robust to weathers it never saw. Training follows whole
episodes' split into training and validation, keeps the best checkpoint by validation
loss, and picks up from its last checkpoint when rerun in the same run directory. With
``il.ema_decay`` the weights validated, kept and returned are a moving average of the
trained ones (torch's ``AveragedModel``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torchrl.envs import Compose, Transform
from tqdm import tqdm

from cirl_trl.checkpoints import save_checkpoint
from cirl_trl.data.demos import episode_split, load_demos
from cirl_trl.envs.commands import COMMAND_NAMES, NUM_COMMANDS
from cirl_trl.envs.town_env import camera_view
from cirl_trl.errors import CheckpointError, DatasetError
from cirl_trl.guards import FiniteGuard, gradient_norm
from cirl_trl.imitation.augment import PhotometricAugment
from cirl_trl.loggers import make_logger
from cirl_trl.models import BranchedActorNet, build_actor
from cirl_trl.models.checkpoint import describe_transform, load_actor
from cirl_trl.models.precision import precision_autocast

ACTIONS = ("steer", "throttle", "brake")
T = TypeVar("T")

logger = logging.getLogger(__name__)


def imitation_loss(net: BranchedActorNet, batch: TensorDictBase, weights: Mapping[str, float]
                   ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """CIL's weighted L2 loss of a preprocessed batch, and its parts (per action, speed,
    per-sample total for the per-branch figures)."""
    action, speed_pred = net(batch.get("image"), batch.get("speed"), batch.get("command"))
    target = batch.get("expert_action")
    squared = (action - target) ** 2
    per_action = {name: squared[:, k] for k, name in enumerate(ACTIONS)}
    speed_error = ((speed_pred - batch.get("speed")) / net.speed_scale_kmh).squeeze(-1) ** 2
    per_sample = sum(weights[name] * per_action[name] for name in ACTIONS)
    per_sample = per_sample + weights["speed"] * speed_error
    parts = {"per_sample": per_sample.detach(), "speed": speed_error.detach(),
             **{f"abs_{n}": (action - target)[:, k].abs().detach()
                for k, n in enumerate(ACTIONS)}}
    return per_sample.mean(), parts


BATCH_KEYS = ("image", "speed", "command", "expert_action")


def _preprocess(frames: TensorDictBase, index: torch.Tensor, transforms: Transform
                ) -> TensorDictBase:
    # index_select copies each frame's bytes at once; frames[index] gathers element by
    # element (13 ms against 0.7 ms for a batch of 120 images)
    batch = TensorDict({key: torch.index_select(frames.get(key), 0, index)
                        for key in BATCH_KEYS}, batch_size=index.shape)
    return transforms(batch)


SAMPLINGS = ("uniform", "command")


def batch_sampler(commands: torch.Tensor, sampling: str, braking: torch.Tensor | None = None,
                  brake_share: float | None = None
                  ) -> Callable[[np.random.Generator, int], torch.Tensor]:
    """Draws batches of positions into ``commands`` (the training frames' commands):
    ``uniform`` over the frames, or ``command``: each command equally likely, then a frame of
    it (turn commands are about a tenth of the driving; balanced, each branch sees a quarter
    of every batch).

    ``brake_share``: within each of those groups, this share of the draws is of frames where
    the expert brakes (``braking``, a bool per frame), the rest of the others (the expert
    brakes in about a tenth of the Nav. dynamic frames, mostly for the car ahead); ``None``:
    as the frames come. A group without frames of one kind draws from the other."""
    if sampling not in SAMPLINGS:
        raise ValueError(f"il.sampling={sampling!r}: must be one of {', '.join(SAMPLINGS)}")
    if sampling == "uniform":
        groups = [torch.arange(len(commands))]
    else:
        groups = [torch.nonzero(commands == c).reshape(-1) for c in range(NUM_COMMANDS)]
    groups = [g for g in groups if len(g)]
    if brake_share is not None:
        if braking is None:
            raise ValueError("brake_share needs each frame's braking")
        groups = [[part for part in (g[braking[g]], g[~braking[g]]) if len(part)]
                  for g in groups]
    else:
        groups = [[g] for g in groups]

    def pick(rng: np.random.Generator, group: list[torch.Tensor], size: int) -> torch.Tensor:
        if len(group) == 1:
            return group[0][torch.as_tensor(rng.integers(len(group[0]), size=size))]
        n_brake = int(rng.binomial(size, brake_share))
        return torch.cat([part[torch.as_tensor(rng.integers(len(part), size=n))]
                          for part, n in zip(group, (n_brake, size - n_brake), strict=True)])

    def draw(rng: np.random.Generator, size: int) -> torch.Tensor:
        which = rng.integers(len(groups), size=size)
        return torch.cat([pick(rng, groups[g], int((which == g).sum()))
                          for g in range(len(groups))])
    return draw


def _prefetched(make: Callable[[], T], count: int) -> Iterator[T]:
    """``count`` results of ``make``, each made in a thread while the one before is in use
    (batch assembly overlaps the training step); made one after the other, in order."""
    if count < 1:
        return
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="imitation-batches") as pool:
        pending = pool.submit(make)
        for made in range(1, count + 1):
            result = pending.result()
            if made < count:
                pending = pool.submit(make)
            yield result


def _validate(net: BranchedActorNet, frames: TensorDictBase, index: torch.Tensor,
              transforms: Transform, weights: Mapping[str, float], batch_size: int
              ) -> dict[str, float]:
    device = next(net.parameters()).device
    net.eval()
    sums: dict[str, float] = {}
    per_branch = torch.zeros(NUM_COMMANDS)
    per_branch_n = torch.zeros(NUM_COMMANDS)
    with torch.no_grad():
        for start in range(0, len(index), batch_size):
            batch = _preprocess(frames, index[start:start + batch_size], transforms)
            _, parts = imitation_loss(net, batch.to(device), weights)
            parts = {k: v.cpu() for k, v in parts.items()}
            for key in ("per_sample", "speed", *(f"abs_{n}" for n in ACTIONS)):
                sums[key] = sums.get(key, 0.0) + float(parts[key].sum())
            command = batch.get("command").reshape(-1)
            per_branch.index_add_(0, command, parts["per_sample"])
            per_branch_n.index_add_(0, command, torch.ones_like(parts["per_sample"]))
    net.train()
    n = max(len(index), 1)
    metrics = {"val/loss": sums["per_sample"] / n, "val/speed_loss": sums["speed"] / n}
    metrics.update({f"val/mae_{a}": sums[f"abs_{a}"] / n for a in ACTIONS})
    for c, name in enumerate(COMMAND_NAMES):
        if per_branch_n[c] > 0:
            metrics[f"val/branch_{name.lower()}_loss"] = float(per_branch[c] / per_branch_n[c])
    return metrics


def train_imitation(data_path: str | Path, run_dir: str | Path, model_cfg: Mapping[str, Any],
                    transforms: Mapping[str, Transform], il: Mapping[str, Any],
                    progress: bool = True, logger_cfg: Mapping[str, Any] | None = None,
                    device: str = "cpu", camera: Mapping[str, Any] | None = None
                    ) -> tuple[dict[str, Any], BranchedActorNet]:
    """Train the branched actor on the data set at ``data_path``; a summary of the run and
    the trained actor (its last state, as in ``checkpoints/last.pt``).

    ``transforms`` are the env's image transforms (name -> torchrl transform), applied to
    each batch; ``il`` holds the stage's settings (``conf/il/default.yaml``); ``logger_cfg``
    a logger node (``conf/logger``; None: csv under ``run_dir/logs``); ``device`` where the
    network trains (batches are read and augmented on the CPU, in a thread of their own,
    then moved there); ``camera``: the env's camera config, whose images the data set must
    hold, recorded in the checkpoints (None: neither checked nor recorded).
    """
    run_dir = Path(run_dir)
    frames, manifest = load_demos(data_path)
    view = camera_view(camera) if camera is not None else None
    if view is not None and list(manifest["image_shape"][:2]) != [view["height_px"],
                                                                  view["width_px"]]:
        raise DatasetError(
            f"{data_path}: its images are {manifest['image_shape'][0]} x "
            f"{manifest['image_shape'][1]}, the env's {view['kind']} camera gives "
            f"{view['height_px']} x {view['width_px']}; collect the data with this camera or "
            f"set env.base_env.config.camera as it was collected")
    preprocess = Compose(*[t for t in transforms.values() if t is not None])
    torch.manual_seed(il["seed"])
    last = run_dir / "checkpoints" / "last.pt"
    # resume: a rerun in the same run directory continues from its last checkpoint
    net, resumed = load_actor(last, model_cfg) if last.exists() else (build_actor(model_cfg),
                                                                      None)
    net.to(device)
    sample = _preprocess(frames, torch.arange(1), preprocess)
    if tuple(sample.get("image").shape[-3:]) != net.image_shape:
        raise DatasetError(
            f"{data_path}: its images ({manifest['image_shape']}) become "
            f"{tuple(sample.get('image').shape[-3:])} after the env's transforms, the model "
            f"takes {net.image_shape}; change the crop (env.transforms.crop) or the model")
    train_index, val_index = episode_split(frames, il["validation_fraction"], il["split_seed"])
    if il["exclude_perturbed"]:
        keep = ~frames.get("perturbed")[train_index]
        train_index = train_index[keep]
    if not len(train_index):
        raise DatasetError(f"{data_path}: no training frame left after the split")
    validation_episodes = torch.unique(frames.get("episode").reshape(-1)[val_index]).tolist()
    val_index = val_index[: il["max_validation_frames"]]
    # fused: one kernel for all the parameters (2 ms a step against 7 ms on the CPU)
    optimizer = torch.optim.Adam(net.parameters(), lr=il["lr"], weight_decay=il["weight_decay"],
                                 fused=True)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, il["lr_decay_steps"],
                                                il["lr_decay_factor"])
    # BatchNorm's running statistics are averaged with the weights (use_buffers)
    averaged = AveragedModel(net, multi_avg_fn=get_ema_multi_avg_fn(il["ema_decay"]),
                             use_buffers=True) if il.get("ema_decay") is not None else None
    shipped = averaged.module if averaged is not None else net
    step, best = 0, float("inf")
    logger.info("imitation in %s: %d steps of batch %d, device=%s; %s: %d training frames, %d "
                "validation frames of %d episodes", run_dir, il["steps"], il["batch_size"],
                device, data_path, len(train_index), len(val_index), len(validation_episodes))
    if resumed is not None:
        optimizer.load_state_dict(resumed["optimizer"])
        scheduler.load_state_dict(resumed["scheduler"])
        step, best = resumed["step"], resumed["best_val_loss"]
        torch.set_rng_state(resumed["torch_rng"])
        if ("averaged" in resumed) != (averaged is not None):
            raise CheckpointError(
                f"{last}: saved with{'out' if averaged is not None else ''} an average of the "
                f"weights, so it cannot resume with il.ema_decay={il.get('ema_decay')}; use a "
                f"new run directory or the il.ema_decay it was trained with")
        if averaged is not None:
            net.load_state_dict(resumed["trained_state_dict"])
            averaged.load_state_dict(resumed["averaged"])
        logger.info("resumed from %s at step %d (best validation loss %.4g)", last, step, best)
    metrics_logger = make_logger(logger_cfg, run_dir, "imitation")
    weights = dict(il["loss_weights"])
    rng = np.random.default_rng(il["seed"] + step)
    generator = torch.Generator().manual_seed(il["seed"] + step)
    total = il["steps"]
    bar = tqdm(total=total, initial=step, desc="imitation", unit="step", disable=not progress)
    start_time, trained = time.perf_counter(), 0
    guard = FiniteGuard(il["nonfinite"], "imitation")
    net.train()
    expert_brake = frames.get("expert_action")[train_index][:, ACTIONS.index("brake")]
    draw = batch_sampler(frames.get("command")[train_index].reshape(-1), il["sampling"],
                         expert_brake > 0, il.get("brake_share"))

    augment = PhotometricAugment(il["augment"], generator, il["seed"])

    def next_batch() -> TensorDictBase:
        batch = _preprocess(frames, train_index[draw(rng, il["batch_size"])], preprocess)
        if il["augment"]["enabled"]:
            batch.set("image", augment(batch.get("image")))
        return batch

    for batch in _prefetched(next_batch, total - step):
        with precision_autocast(device, il["precision"]):
            loss, _ = imitation_loss(net, batch.to(device), weights)
        optimizer.zero_grad()
        loss.backward()
        if guard.ok(step + 1, {"loss": loss, "gradient": gradient_norm(net.parameters())}):
            optimizer.step()
            if averaged is not None:
                averaged.update_parameters(net)
        scheduler.step()
        step += 1
        trained += il["batch_size"]
        bar.update(1)
        if step % il["log_every_steps"] == 0:
            metrics_logger.log_scalar("train/loss", loss.item(), step=step)
            bar.set_postfix(loss=f"{loss.item():.4f}")
        if step % il["eval_every_steps"] == 0 or step == total:
            metrics = _validate(shipped, frames, val_index, preprocess, weights,
                                il["batch_size"]) if len(val_index) else {}
            metrics["time/samples_per_s"] = trained / (time.perf_counter() - start_time)
            for key, value in metrics.items():
                metrics_logger.log_scalar(key, value, step=step)
            val_loss = metrics.get("val/loss", loss.item())
            payload = {"model_config": net.config, "state_dict": shipped.state_dict(),
                       "preprocess": {k: describe_transform(t) for k, t in transforms.items()},
                       "step": step, "val_loss": val_loss, "data": str(data_path),
                       **({"camera": view} if view is not None else {})}
            improved = val_loss < best
            if improved:
                best = val_loss
                save_checkpoint(run_dir / "checkpoints" / "best.pt", payload)
            trained_state = {"trained_state_dict": net.state_dict(),
                             "averaged": averaged.state_dict()} if averaged is not None else {}
            save_checkpoint(last, {**payload, **trained_state, "best_val_loss": best,
                                   "optimizer": optimizer.state_dict(),
                                   "scheduler": scheduler.state_dict(),
                                   "torch_rng": torch.get_rng_state()})
            logger.info("step %d of %d: validation loss %.4g%s; checkpoint %s", step, total,
                        val_loss, ", the best so far (best.pt)" if improved else "", last)
    bar.close()
    seconds = time.perf_counter() - start_time
    summary = {"steps": step, "best_val_loss": best, "train_frames": len(train_index),
               "val_frames": len(val_index), "validation_episodes": validation_episodes,
               "steps_this_run": trained // il["batch_size"],
               "samples_per_s": trained / seconds if trained else 0.0,
               "skipped_batches": guard.skipped,
               "best_checkpoint": str(run_dir / "checkpoints" / "best.pt")}
    logger.info("imitation finished at step %d (%d this run, %.0f samples/s): best validation "
                "loss %.4g in %s", step, summary["steps_this_run"], summary["samples_per_s"],
                best, summary["best_checkpoint"])
    return summary, shipped.cpu().eval()
