"""Train the modular pipeline's perception (semantic segmentation) and score its IoU on
CoRL2017's four conditions; resumable.

    python recipes/train_perception.py                       # about 10 min on 2 free cores
    python recipes/train_perception.py steps=4000 frames=16000
    python recipes/train_perception.py hydra.run.dir=runs/perception_a   # rerun to resume
"""

from __future__ import annotations

import json

import hydra
import torch
import torchrl.trainers.algorithms.configs  # noqa: F401  registers torchrl's config nodes
from omegaconf import DictConfig

from cirl_trl.config import recipe
from cirl_trl.modular.train import train_perception


@hydra.main(config_path="../conf", config_name="train_perception", version_base="1.3")
@recipe("train_perception")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(cfg.num_threads)
    run_dir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    print(json.dumps(train_perception(cfg, run_dir), indent=2))


if __name__ == "__main__":
    main()
