"""Collect the expert's demonstrations into a memory-mapped data set (resumable).

    python recipes/collect_demos.py                          # 100,000 frames to data/demos
    python recipes/collect_demos.py data.frames=null data.hours=14   # the paper's size
"""

from __future__ import annotations

import json
import time

import hydra
from omegaconf import DictConfig, OmegaConf

from cirl_trl.config import recipe
from cirl_trl.data.collect import collect_demos, frames_for


@hydra.main(config_path="../conf", config_name="collect_demos", version_base="1.3")
@recipe("collect_demos")
def main(cfg: DictConfig) -> None:
    config = OmegaConf.to_container(cfg.env.base_env.config, resolve=True)
    config.update(town=cfg.town, pose_index=None)  # random routes of the training town
    variations = [{"weather": w, "task": t} for t in cfg.tasks for w in cfg.weathers]
    start = time.perf_counter()
    manifest = collect_demos(
        hydra.utils.to_absolute_path(cfg.data.path), frames_for(cfg.data.frames, cfg.data.hours),
        config, variations, OmegaConf.to_container(cfg.perturbation, resolve=True),
        OmegaConf.to_container(cfg.stops, resolve=True),
        **OmegaConf.to_container(cfg.collection, resolve=True))
    seconds = time.perf_counter() - start
    summary = {k: manifest[k] for k in ("frames", "episodes", "perturbed_frames", "hours")}
    print(json.dumps({**summary, "counts": manifest["counts"]}, indent=2))
    print(f"{cfg.data.path}: {manifest['frames']} frames; this run took {seconds:.1f} s")


if __name__ == "__main__":
    main()
