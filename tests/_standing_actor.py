"""An imitation checkpoint whose actor stands: what CIL's agent rules are there to restart."""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import OmegaConf

from cirl_trl.checkpoints import save_checkpoint
from cirl_trl.models import build_actor

SMALL = OmegaConf.to_container(OmegaConf.load(Path(__file__).resolve().parents[1]
                                              / "conf/model/cil_small.yaml"))


def standing_checkpoint(path: Path) -> Path:
    """An actor with no throttle and no brake anywhere, whose speed head says 30 km/h (a
    scene to drive in): driven bare it stands for good."""
    net = build_actor(SMALL).eval()
    with torch.no_grad():
        for branch in net.branches:
            branch[-1].weight.zero_()
            branch[-1].bias.copy_(torch.tensor([0.0, -10.0, -10.0]))
        net.speed_head[-1].weight.zero_()
        net.speed_head[-1].bias.fill_(30.0 / net.speed_scale_kmh)
    return save_checkpoint(path, {"model_config": net.config, "state_dict": net.state_dict()})
