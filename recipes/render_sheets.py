"""Render the documentation sheets: both cameras under every weather, the forward camera
beside the top-down one, and every town's look (its overview and both cameras' views).

    python recipes/render_sheets.py   # docs/weathers.png, docs/forward_camera.png, docs/towns.png
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf
from PIL import Image

from cirl_trl.config import recipe
from cirl_trl.envs.sheets import forward_sheet, town_sheet, weather_sheet
from cirl_trl.envs.towns import TOWN_NAMES


@hydra.main(config_path="../conf", config_name="render_sheets", version_base="1.3")
@recipe("render_sheets")
def main(cfg: DictConfig) -> None:
    out = Path(hydra.utils.to_absolute_path(cfg.out_dir))
    out.mkdir(parents=True, exist_ok=True)
    view = OmegaConf.to_container(cfg.weather_view, resolve=True)
    sheets = {"weathers.png": weather_sheet(view, cfg.seed, cfg.warmup_steps),
              "forward_camera.png": forward_sheet(view, cfg.seed, list(cfg.forward_steps)),
              "towns.png": town_sheet(TOWN_NAMES, view, cfg.seed, cfg.warmup_steps)}
    for name, sheet in sheets.items():
        Image.fromarray(sheet).save(out / name, optimize=True)
        print(f"written {out / name} ({sheet.shape[1]} x {sheet.shape[0]})")


if __name__ == "__main__":
    main()
