"""Learning curves of RL runs on one plot (their eval.json histories).

    python recipes/plot_rl_curves.py \\
        'runs={cirl: runs/train_rl/<a>, rl_scratch: runs/train_rl/<b>}' out=docs/rl_curves.png
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig, OmegaConf

from cirl_trl.config import recipe
from cirl_trl.reinforcement.curves import plot_learning_curves


@hydra.main(config_path="../conf", config_name="plot_rl_curves", version_base="1.3")
@recipe("plot_rl_curves")
def main(cfg: DictConfig) -> None:
    runs = OmegaConf.to_container(cfg.runs, resolve=True) if cfg.runs else {}
    print(f"written {plot_learning_curves(runs, cfg.out, cfg.title)}")


if __name__ == "__main__":
    main()
