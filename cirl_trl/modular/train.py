"""Train the modular pipeline's perception and score it on CoRL2017's four conditions.

The segmentation net learns the camera's semantic labels from frames of the training
town under the training weathers (the autopilot driving, see ``perception_data``), with
class-weighted cross-entropy (lane markings and pedestrians cover a fraction of a percent
of the pixels) and the imitation stage's photometric augmentation. A rerun in the same
run directory picks up from ``checkpoints/last.pt``; at the end the net is written to
``checkpoints/perception.pt`` and its IoU on held-out frames of each condition to
``iou.json`` and ``iou.md``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from cirl_trl.checkpoints import read_checkpoint
from cirl_trl.config import resolve_device
from cirl_trl.envs.conditions import CONDITIONS
from cirl_trl.envs.town_env import camera_view
from cirl_trl.errors import CheckpointError
from cirl_trl.guards import FiniteGuard, gradient_norm
from cirl_trl.imitation.augment import PhotometricAugment
from cirl_trl.loggers import make_logger
from cirl_trl.modular.perception_data import load_or_collect
from cirl_trl.modular.segmentation import (
    CLASS_NAMES,
    NUM_CLASSES,
    PERCEPTION_KIND,
    SegmentationNet,
    confusion_matrix,
    images_to_input,
    iou_from_confusion,
    predict_labels,
    save_perception,
)

CONDITION_SEED_STRIDE = 100_000
"""The held-out frames of condition ``i`` are seeded ``seed + (i + 1) * stride``: routes,
traffic and perturbations the training frames never had."""

logger = logging.getLogger(__name__)


def perception_camera(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The camera whose frames the net learns: the env's (``env.base_env.config.camera``)."""
    return dict(cfg["env"]["base_env"]["config"]["camera"])


def frame_specs(cfg: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """What to collect: ``train`` (the training town and weathers) and each condition's
    held-out frames, as ``collect_frames`` arguments, through the camera of ``cfg``'s env."""
    common = {"every_k": cfg["every_k"], "tasks": list(cfg["tasks"]),
              "perturbation": dict(cfg["perturbation"]), "camera": perception_camera(cfg)}
    training = CONDITIONS["training"]
    specs = {"train": {"town": training.town, "weathers": list(training.weathers),
                       "frames": cfg["frames"], "seed": cfg["seed"], **common}}
    for i, name in enumerate(CONDITIONS):
        condition = CONDITIONS[name]
        specs[name] = {"town": condition.town, "weathers": list(condition.weathers),
                       "frames": cfg["eval_frames"],
                       "seed": cfg["seed"] + (i + 1) * CONDITION_SEED_STRIDE, **common}
    return specs


def class_weights(labels: np.ndarray, power: float) -> torch.Tensor:
    """Cross-entropy weights ``frequency ** -power``, normalised so an average pixel weighs 1;
    classes absent from ``labels`` get the rarest present class's weight."""
    freq = np.bincount(labels.reshape(-1), minlength=NUM_CLASSES) / labels.size
    floor = freq[freq > 0].min()
    weights = np.maximum(freq, floor) ** -power
    return torch.tensor(weights / (weights * freq).sum(), dtype=torch.float32)


def learning_rate(step: int, steps: int, lr: float, warmup_steps: int) -> float:
    """Linear warm-up, then cosine decay to 1 % of ``lr`` at ``steps``."""
    if step < warmup_steps:
        return lr * (step + 1) / warmup_steps
    t = min(1.0, (step - warmup_steps) / max(1, steps - warmup_steps))
    return lr * (0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * t)))


def score(net: SegmentationNet, frames: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Mean and per-class IoU of ``net`` on labelled frames (``None`` for a class in neither
    the labels nor the prediction)."""
    confusion = confusion_matrix(predict_labels(net, frames["image"]), frames["labels"])
    per_class, mean = iou_from_confusion(confusion)
    return {"mean_iou": mean, "frames": len(frames["image"]),
            "per_class": {n: None if np.isnan(v) else float(v)
                          for n, v in zip(CLASS_NAMES, per_class, strict=True)}}


def _iou_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    header = ["condition", "frames", "mean IoU", *CLASS_NAMES]
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    for name, r in results.items():
        cells = [CONDITIONS[name].title, str(r["frames"]), f"{r['mean_iou']:.3f}",
                 *("-" if v is None else f"{v:.3f}" for v in r["per_class"].values())]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _resume(last: Path, model_config: Mapping[str, Any]) -> dict[str, Any] | None:
    if not last.exists():
        return None
    payload = read_checkpoint(last, kind=PERCEPTION_KIND)
    for key in sorted(set(payload["model_config"]) | set(model_config)):
        if payload["model_config"].get(key) != model_config.get(key):
            raise CheckpointError(
                f"{last} holds another architecture: {key}={payload['model_config'].get(key)!r}"
                f" in the file, {model_config.get(key)!r} asked for; use a new run directory")
    return payload


def train_perception(cfg: Mapping[str, Any] | DictConfig, run_dir: str | Path,
                     progress: bool = True) -> dict[str, Any]:
    """Collect (or reuse) the frames, train (or resume) the net, score it; a summary.

    ``cfg`` holds the settings of ``conf/train_perception.yaml``.
    """
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    run_dir = Path(run_dir)
    device = resolve_device(cfg.get("device", "cpu"))
    data = {name: load_or_collect(run_dir / "frames" / f"{name}.npz", spec, cfg["workers"],
                                  cfg["envs_per_worker"])
            for name, spec in frame_specs(cfg).items()}
    train = data.pop("train")
    torch.manual_seed(cfg["seed"])
    net = SegmentationNet(**cfg["model"])
    last = run_dir / "checkpoints" / "last.pt"
    resumed = _resume(last, net.config)
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg["lr"],
                                 weight_decay=cfg["weight_decay"])
    generator = torch.Generator().manual_seed(cfg["seed"])
    step = 0
    logger.info("perception in %s: %d steps of batch %d on %d frames, device=%s", run_dir,
                cfg["steps"], cfg["batch_size"], len(train["image"]), device)
    if resumed is not None:
        net.load_state_dict(resumed["state_dict"])
        optimizer.load_state_dict(resumed["optimizer"])
        generator.set_state(resumed["generator"])
        step = resumed["step"]
        logger.info("resumed from %s at step %d", last, step)
    net.to(device).to(memory_format=torch.channels_last)  # faster convolutions on CPUs
    weights = class_weights(train["labels"], cfg["class_weight_power"]).to(device)
    images, labels = torch.from_numpy(train["image"]), torch.from_numpy(train["labels"])
    metrics_logger = make_logger(cfg.get("logger"), run_dir, "perception")
    guard = FiniteGuard(cfg["nonfinite"], "perception")
    total, batch_size = cfg["steps"], cfg["batch_size"]
    bar = tqdm(total=total, initial=step, desc="perception", unit="step", disable=not progress)
    trained, seconds = 0, 0.0

    def checkpoint() -> None:
        save_perception(last, net, {"step": step, "optimizer": optimizer.state_dict(),
                                    "generator": generator.get_state()})

    augment = PhotometricAugment(cfg["augment"], generator, cfg["seed"])
    net.train()
    while step < total:
        start = time.perf_counter()
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(step, total, cfg["lr"], cfg["warmup_steps"])
        index = torch.randint(len(images), (batch_size,), generator=generator)
        x = images_to_input(images[index])
        if cfg["augment"]["enabled"]:
            x = augment(x)
        x = x.to(device).contiguous(memory_format=torch.channels_last)
        loss = F.cross_entropy(net(x), labels[index].to(device).long(), weight=weights)
        optimizer.zero_grad()
        loss.backward()
        if guard.ok(step + 1, {"loss": loss, "gradient": gradient_norm(net.parameters())}):
            optimizer.step()
        step += 1
        trained += batch_size
        seconds += time.perf_counter() - start
        bar.update(1)
        if step % cfg["log_every_steps"] == 0:
            metrics_logger.log_scalar("train/loss", loss.item(), step=step)
            metrics_logger.log_scalar("time/samples_per_s", trained / seconds, step=step)
            bar.set_postfix(loss=f"{loss.item():.3f}", samples_per_s=f"{trained / seconds:.0f}")
        if step % cfg["eval_every_steps"] == 0 or step == total:
            mean_iou = score(net, data["training"])["mean_iou"]
            metrics_logger.log_scalar("eval/mean_iou", mean_iou, step=step)
            net.train()
            checkpoint()
            logger.info("step %d of %d: mean IoU %.3f on the training condition; checkpoint %s",
                        step, total, mean_iou, last)
    bar.close()
    net.eval()
    trained_on = {"frames": frame_specs(cfg)["train"], "steps": step,
                  "camera": camera_view(perception_camera(cfg))}
    save_perception(run_dir / "checkpoints" / "perception.pt", net.cpu(), trained_on)
    results = {name: score(net, frames) for name, frames in data.items()}
    (run_dir / "iou.json").write_text(json.dumps(results, indent=2) + "\n")
    (run_dir / "iou.md").write_text(_iou_table(results))
    samples_per_s = trained / seconds if trained else None
    logger.info("perception finished at step %d: mean IoU %s; net in %s, IoU in %s", step,
                ", ".join(f"{name} {r['mean_iou']:.3f}" for name, r in results.items()),
                run_dir / "checkpoints" / "perception.pt", run_dir / "iou.json")
    if trained:
        print(f"perception: {samples_per_s:.0f} training samples/s over {trained // batch_size} "
              f"steps of batch {batch_size}")
    return {"steps": step, "steps_this_run": trained // batch_size,
            "samples_per_s": samples_per_s, "train_frames": len(images),
            "mean_iou": {name: r["mean_iou"] for name, r in results.items()},
            "checkpoint": str(run_dir / "checkpoints" / "perception.pt")}
