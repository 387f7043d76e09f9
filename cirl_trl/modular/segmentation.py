"""The perception of the modular pipeline (MP): a semantic segmentation network.

The camera's semantic labels (``SemanticClass``) are rendered from the same raster as its
colours, so every training frame comes with exact per-pixel labels. The network is a small
fully-convolutional encoder-decoder (U-Net style): three stride-2 stages give the context
that tells a junction from a road (they share a colour), the skip connections keep the
one-pixel lane markings and pedestrians at full resolution.
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from cirl_trl.checkpoints import read_checkpoint, save_checkpoint
from cirl_trl.envs.raster import SemanticClass
from cirl_trl.errors import CheckpointError
from cirl_trl.models.precision import precision_autocast

NUM_CLASSES = len(SemanticClass)
CLASS_NAMES = tuple(c.name.lower() for c in SemanticClass)
PERCEPTION_KIND = "cirl_trl/perception"


def _conv(in_channels: int, out_channels: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False),
                         nn.BatchNorm2d(out_channels), nn.ReLU(inplace=True))


class SegmentationNet(nn.Module):
    """Images ``(N, 3, H, W)`` float in [0, 1] -> class logits ``(N, NUM_CLASSES, H, W)``.

    ``channels[i]`` is the width at 1 / 2**i of the input resolution; any H and W work
    (each decoder stage is resized to its skip's size). ``config`` rebuilds the net.
    """

    def __init__(self, channels: Sequence[int] = (8, 16, 32, 64),
                 num_classes: int = NUM_CLASSES) -> None:
        super().__init__()
        channels = [int(c) for c in channels]
        if len(channels) < 2 or min(channels) < 1:
            raise ValueError(f"channels={channels!r}: at least two positive widths")
        self.config = {"channels": channels, "num_classes": int(num_classes)}
        self.stem = nn.Sequential(_conv(3, channels[0]), _conv(channels[0], channels[0]))
        self.down = nn.ModuleList(
            nn.Sequential(_conv(a, b, stride=2), _conv(b, b))
            for a, b in itertools.pairwise(channels))
        self.up = nn.ModuleList(
            _conv(b + a, a) for a, b in itertools.pairwise(channels))
        self.head = nn.Conv2d(channels[0], num_classes, 1)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.stem(images)
        skips = [x]
        for stage in self.down:
            x = stage(x)
            skips.append(x)
        skips.pop()
        for stage, skip in zip(reversed(self.up), reversed(skips), strict=True):
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = stage(torch.cat([x, skip], dim=1))
        return self.head(x)


def fold_batch_norms(net: SegmentationNet) -> SegmentationNet:
    """An eval-mode copy of ``net`` whose batch norms are folded into the convolutions before
    them, its weights channels-last as the camera's images are: the same function up to
    rounding, without an eval batch norm's own pass over channels-last maps (MP's scoring
    1.18x faster on an AVX2 CPU, every episode the same; EXPERIMENTS E83). For scoring
    only: the copy cannot train."""
    folded = copy.deepcopy(net).eval()
    for block in folded.modules():
        if (isinstance(block, nn.Sequential) and len(block) == 3
                and isinstance(block[0], nn.Conv2d) and isinstance(block[1], nn.BatchNorm2d)):
            block[0] = fuse_conv_bn_eval(block[0], block[1])
            block[1] = nn.Identity()
    return folded.to(memory_format=torch.channels_last)


def images_to_input(images: np.ndarray | torch.Tensor) -> torch.Tensor:
    """uint8 ``(N, H, W, 3)`` camera images -> the net's float ``(N, 3, H, W)`` in [0, 1]."""
    images = torch.as_tensor(images)
    return images.permute(0, 3, 1, 2).float().div_(255.0)


@torch.no_grad()
def predict_labels(net: SegmentationNet, images: np.ndarray | torch.Tensor,
                   batch_size: int = 256, precision: str = "float32") -> torch.Tensor:
    """The most likely class of every pixel of uint8 ``(N, H, W, 3)`` images: ``(N, H, W)``
    int64 on the CPU, predicted in batches on the net's device, its convolutions in
    ``precision`` (a key of ``models.precision.PRECISIONS``)."""
    device = next(net.parameters()).device
    was_training = net.training
    net.eval()
    with precision_autocast(device, precision):
        out = [net(images_to_input(images[i:i + batch_size]).to(device)).argmax(1).cpu()
               for i in range(0, len(images), batch_size)]
    net.train(was_training)
    return torch.cat(out) if out else torch.zeros((0, *images.shape[1:3]), dtype=torch.int64)


def confusion_matrix(pred: np.ndarray | torch.Tensor, target: np.ndarray | torch.Tensor,
                     num_classes: int = NUM_CLASSES) -> np.ndarray:
    """``(num_classes, num_classes)`` pixel counts: row the true class, column the predicted."""
    pred = torch.as_tensor(pred).reshape(-1).long()
    target = torch.as_tensor(target).reshape(-1).long()
    counts = torch.bincount(target * num_classes + pred, minlength=num_classes**2)
    return counts.reshape(num_classes, num_classes).numpy()


def iou_from_confusion(confusion: np.ndarray) -> tuple[np.ndarray, float]:
    """Per-class IoU (NaN for a class in neither prediction nor target) and their mean."""
    tp = np.diag(confusion).astype(float)
    union = confusion.sum(0) + confusion.sum(1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, tp / np.maximum(union, 1), np.nan)
    present = ~np.isnan(iou)
    return iou, float(iou[present].mean()) if present.any() else float("nan")


def mean_iou(pred: np.ndarray | torch.Tensor, target: np.ndarray | torch.Tensor,
             num_classes: int = NUM_CLASSES) -> tuple[np.ndarray, float]:
    """Per-class intersection over union of label maps (NaN where a class is in neither)
    and the mean over the classes present in either."""
    return iou_from_confusion(confusion_matrix(pred, target, num_classes))


def save_perception(path: str | Path, net: SegmentationNet,
                    extra: Mapping[str, Any] | None = None) -> Path:
    """Write the net (its config and weights) and ``extra`` entries, checksummed, atomically."""
    payload = {**dict(extra or {}), "model_config": dict(net.config),
               "state_dict": net.state_dict()}
    return save_checkpoint(path, payload, kind=PERCEPTION_KIND)


def load_perception(path: str | Path) -> tuple[SegmentationNet, dict[str, Any]]:
    """The segmentation net stored at ``path`` (in eval mode, on the CPU) and the payload."""
    payload = read_checkpoint(path, kind=PERCEPTION_KIND)
    try:
        net = SegmentationNet(**payload["model_config"])
        net.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"{path}: not a usable perception checkpoint: "
                              f"{str(err).splitlines()[0]}") from err
    net.eval()
    return net, payload
