"""Draw a town's benchmark pose pairs: 25 routes per CoRL2017 task and 25 new-path
Navigation routes, written to ``cirl_trl/envs/pose_pairs_data/<town>.json``.

    python recipes/draw_pose_pairs.py town=town2                # a town without pairs yet
    python recipes/draw_pose_pairs.py town=town2 replace=true   # redraw (voids its results)
"""

from __future__ import annotations

import shlex
import sys

import hydra
from omegaconf import DictConfig

from cirl_trl.config import recipe
from cirl_trl.envs.pose_pairs import PAIRS_DIR, draw_town_pairs, pairs_text
from cirl_trl.errors import ConfigError
from cirl_trl.files import atomic_write_text
from cirl_trl.pipeline import git_commit


@hydra.main(config_path="../conf", config_name="draw_pose_pairs", version_base="1.3")
@recipe("draw_pose_pairs")
def main(cfg: DictConfig) -> None:
    path = PAIRS_DIR / f"{cfg.town}.json"
    if path.exists() and not cfg.replace:
        raise ConfigError(f"town={cfg.town!r} has its pairs already (the benchmark of "
                          f"{cfg.town}): pass replace=true to draw them again, which voids "
                          f"every result on {cfg.town} ({path})")
    pairs = draw_town_pairs(cfg.town, cfg.seed, cfg.path2_seed)
    command = shlex.join(["python", "recipes/draw_pose_pairs.py", *sys.argv[1:]])
    header = {"town": cfg.town, "drawn_by": f"{command} at {git_commit()}",
              "seed": cfg.seed, "path2_seed": cfg.path2_seed}
    atomic_write_text(path, pairs_text(header, pairs))
    counts = "; ".join(f"{pose_set}: " + ", ".join(f"{len(p)} {task}" for task, p in tasks.items())
                       for pose_set, tasks in pairs.items())
    print(f"written {path} ({counts})")


if __name__ == "__main__":
    main()
