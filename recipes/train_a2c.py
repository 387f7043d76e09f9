"""The paper's "RL (A3C)" baseline: advantage actor-critic from scratch (A2C); resumable.

    python recipes/train_a2c.py                                   # TownBench, the default budget
    python recipes/train_a2c.py a2c.total_frames=10000000         # the paper's 10M steps
    python recipes/train_a2c.py env=gymnasium env.id=Pendulum-v1 model=mlp a2c.workers=1 \\
        a2c.init_std=[0.5]
    python recipes/train_a2c.py hydra.run.dir=runs/a2c_a ...      # rerun to resume that run
    python recipes/evaluate.py policy=runs/a2c_a/checkpoints/actor.pt   # scored as rl_a3c
"""

from __future__ import annotations

import json

import hydra
import torch
import torchrl.trainers.algorithms.configs  # noqa: F401  registers torchrl's config nodes
from omegaconf import DictConfig

from cirl_trl.config import recipe
from cirl_trl.reinforcement import train_a2c


@hydra.main(config_path="../conf", config_name="train_a2c", version_base="1.3")
@recipe("train_a2c")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(cfg.num_threads)
    run_dir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    summary = train_a2c(cfg, run_dir)
    print(json.dumps({k: v for k, v in summary.items() if k != "history"}, indent=2))
    if summary["frames_per_s"]:
        print(f"{summary['frames_this_run']} frames in {summary['wall_time_s']:.0f} s: "
              f"{summary['frames_per_s']:.0f} frames/s (collection alone "
              f"{summary['env_frames_per_s']:.0f} frames/s)")
    print(f"written {run_dir}/eval.json")


if __name__ == "__main__":
    main()
