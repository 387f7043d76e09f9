"""Train the branched actor on demonstrations (the imitation stage); resumable.

    python recipes/train_il.py data_path=data/demos
    python recipes/train_il.py model=cil_paper env.transforms.crop.out_height=88 \\
        env.transforms.crop.out_width=200           # the exact CIL network at 88 x 200
    python recipes/train_il.py hydra.run.dir=runs/il_a   # rerun to resume that run
"""

from __future__ import annotations

import json

import hydra
import torch
import torchrl.trainers.algorithms.configs  # noqa: F401  registers torchrl's config nodes
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from cirl_trl.config import recipe, resolve_device
from cirl_trl.imitation import train_imitation


@hydra.main(config_path="../conf", config_name="train_il", version_base="1.3")
@recipe("train_il")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(cfg.num_threads)
    run_dir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    transforms = {name: instantiate(cfg.env.transforms[name]) for name in ("image", "crop")
                  if cfg.env.transforms.get(name) is not None}
    summary, _ = train_imitation(hydra.utils.to_absolute_path(cfg.data_path), run_dir,
                              OmegaConf.to_container(cfg.model, resolve=True), transforms,
                              OmegaConf.to_container(cfg.il, resolve=True),
                              logger_cfg=cfg.logger, device=resolve_device(cfg.device),
                              camera=OmegaConf.to_container(cfg.env.base_env.config.camera))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
