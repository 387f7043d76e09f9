"""The paper's ablations: one sweep of the RL stage, each run scored, then ablations.md.

    python recipes/ablations.py il_checkpoint=runs/pipeline/<run>/train_il/checkpoints/best.pt \\
        demos=runs/pipeline/<run>/demos
    python recipes/ablations.py il_checkpoint=... 'train_rl=[rl.total_frames=50000]' \\
        names=[none,steer_reward_off]          # a smaller budget, two of them

The sweep alone is a plain Hydra multirun:

    python recipes/train_rl.py -m +ablation=none,steer_reward_off,demo_replay,more_steps \\
        init=il il_checkpoint=...
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from cirl_trl.config import recipe
from cirl_trl.pipeline import StageError, run_ablations


@hydra.main(config_path="../conf", config_name="ablations", version_base="1.3")
@recipe("ablations")
def main(cfg: DictConfig) -> None:
    run_dir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    command = shlex.join(["python", "recipes/ablations.py", *sys.argv[1:]])
    here = Path(__file__).parent
    try:
        run_ablations(list(cfg.names), run_dir, here, here.parent / "conf",
                      hydra.utils.to_absolute_path(cfg.il_checkpoint),
                      hydra.utils.to_absolute_path(cfg.demos), list(cfg.train_rl),
                      list(cfg.evaluate), command)
    except (StageError, ValueError, FileNotFoundError) as err:
        sys.exit(f"ablations stopped: {err}\nfinished stages are kept in {run_dir}")


if __name__ == "__main__":
    main()
