"""Drive one TownBench episode and write its video (camera view | overview with the route).

    python recipes/drive.py                               # autopilot, Nav. dynamic, pose 0
    python recipes/drive.py driver=random env.base_env.config.town=town2
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig, OmegaConf

from cirl_trl.config import recipe
from cirl_trl.expert.drive import drive_episode


@hydra.main(config_path="../conf", config_name="drive", version_base="1.3")
@recipe("drive")
def main(cfg: DictConfig) -> None:
    run_dir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    summary = drive_episode(
        OmegaConf.to_container(cfg.env.base_env.config, resolve=True), driver=cfg.driver,
        seed=cfg.seed, max_steps=cfg.max_steps, frame_every=cfg.frame_every,
        video_path=f"{run_dir}/{cfg.video}")
    for key, value in summary.items():
        print(f"{key:>22}: {value}")


if __name__ == "__main__":
    main()
