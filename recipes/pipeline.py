"""The whole pipeline, stage by stage, and its report (report.md in the run directory).

    python recipes/pipeline.py preset=quick                 # ~10 min on 2 CPU cores
    python recipes/pipeline.py preset=default               # the real result on a CPU
    python recipes/pipeline.py preset=default hydra.run.dir=runs/pipeline/default_a  # resume
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from cirl_trl.config import recipe
from cirl_trl.pipeline import StageError, run_pipeline


@hydra.main(config_path="../conf", config_name="pipeline", version_base="1.3")
@recipe("pipeline")
def main(cfg: DictConfig) -> None:
    run_dir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    command = shlex.join(["python", "recipes/pipeline.py", *sys.argv[1:]])
    try:
        run_pipeline(OmegaConf.to_container(cfg.preset, resolve=True), run_dir,
                     Path(__file__).parent, command)
    except StageError as err:
        sys.exit(f"pipeline stopped: {err}\nfinished stages are kept in {run_dir}; rerun with "
                 f"hydra.run.dir={run_dir} to go on from there")


if __name__ == "__main__":
    main()
