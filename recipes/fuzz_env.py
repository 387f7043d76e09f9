"""Fuzz the simulator: random and adversarial driving, invariants checked at every step.

    python recipes/fuzz_env.py                      # 200,000 steps over every setting
    python recipes/fuzz_env.py steps=20000 towns=[town2]

Writes fuzz.json (counts, endings, the first broken invariants or exceptions); exits with
an error where any invariant broke or the simulator raised.
"""

from __future__ import annotations

import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import hydra
from omegaconf import DictConfig
from tqdm import tqdm

from cirl_trl.config import recipe
from cirl_trl.envs.fuzz import fuzz, merge_fuzz


@hydra.main(config_path="../conf", config_name="fuzz_env", version_base="1.3")
@recipe("fuzz_env")
def main(cfg: DictConfig) -> None:
    sizes = [min(cfg.chunk_steps, cfg.steps - start) for start in range(0, cfg.steps,
                                                                        cfg.chunk_steps)]
    settings = (list(cfg.towns), list(cfg.tasks), list(cfg.weathers), cfg.max_episode_steps)
    start = time.perf_counter()
    with ProcessPoolExecutor(cfg.workers, mp_context=get_context("spawn")) as pool:
        jobs = [pool.submit(fuzz, n, cfg.seed + i, *settings) for i, n in enumerate(sizes)]
        parts = []
        with tqdm(total=cfg.steps, unit="step", desc="fuzzing") as bar:
            for job in jobs:
                parts.append(job.result())
                bar.update(parts[-1]["steps"])
    report = {**merge_fuzz(parts), "wall_s": time.perf_counter() - start}
    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    (run_dir / "fuzz.json").write_text(json.dumps(report, indent=2))
    print(json.dumps({k: v for k, v in report.items() if k != "examples"}, indent=2))
    print(f"written {run_dir / 'fuzz.json'}")
    if report["exceptions"] or report["violations"]:
        sys.exit(f"fuzz_env: {report['exceptions']} exceptions and {report['violations']} "
                 f"broken invariants in {report['steps']} steps; see {run_dir / 'fuzz.json'}")


if __name__ == "__main__":
    main()
