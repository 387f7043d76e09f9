"""CIRL's imitative DDPG stage, or the RL-from-scratch baseline; resumable.

    python recipes/train_rl.py init=il il_checkpoint=runs/train_il/<run>/checkpoints/best.pt
    python recipes/train_rl.py init=scratch                     # the RL baseline, same budget
    python recipes/train_rl.py init=il il_checkpoint=... +ablation=demo_replay   # DDPGfD
    python recipes/train_rl.py env=gymnasium env.id=Pendulum-v1 model=mlp init=scratch \\
        rl.total_frames=20000 rl.warmup_frames=1000 rl.updates_per_frame=1 \\
        rl.actor_optimizer.lr=1e-3 rl.workers=1 rl.eval.every_frames=5000
    python recipes/train_rl.py hydra.run.dir=runs/cirl_a ...    # rerun to resume that run
"""

from __future__ import annotations

import json

import hydra
import torch
import torchrl.trainers.algorithms.configs  # noqa: F401  registers torchrl's config nodes
from omegaconf import DictConfig

from cirl_trl.config import recipe
from cirl_trl.reinforcement import train_ddpg


@hydra.main(config_path="../conf", config_name="train_rl", version_base="1.3")
@recipe("train_rl")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(cfg.num_threads)
    run_dir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    summary = train_ddpg(cfg, run_dir)
    print(json.dumps({k: v for k, v in summary.items() if k != "history"}, indent=2))
    print(f"written {run_dir}/eval.json")


if __name__ == "__main__":
    main()
