"""Score a policy on the TownBench CoRL2017 suite; writes results.json and results.md.

    python recipes/evaluate.py policy=autopilot
    python recipes/evaluate.py policy=runs/train_il/<run>/checkpoints/best.pt \\
        conditions=[training] tasks=[straight,one_turn]
    python recipes/evaluate.py policy=runs/train_rl/<run>/checkpoints/actor.pt
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from cirl_trl.benchmark import autopilot_policy, evaluate, results_table
from cirl_trl.imitation import load_actor
from cirl_trl.models import make_actor


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(1)
    expert = cfg.policy == "autopilot"
    if expert:
        policy, transforms, method = autopilot_policy(), [], "autopilot"
    else:
        net, payload = load_actor(hydra.utils.to_absolute_path(cfg.policy))
        # imitation checkpoints are "il"; the RL stage's actor.pt says cirl or rl_scratch
        policy, method = make_actor(net), payload.get("method", "il")
        transforms = [instantiate(cfg.env.transforms[k]) for k in ("image", "crop")
                      if cfg.env.transforms.get(k) is not None]
    config = OmegaConf.to_container(cfg.env.base_env.config, resolve=True)
    results = evaluate(policy, config, list(cfg.conditions), list(cfg.tasks), cfg.poses,
                       transforms, expert, cfg.nocrash, cfg.workers, cfg.envs_per_worker,
                       cfg.seed, weathers=None if cfg.weathers is None else list(cfg.weathers))
    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    (run_dir / "results.json").write_text(json.dumps({method: results}, indent=2))
    table = results_table(results)
    (run_dir / "results.md").write_text(f"# {method}: success rate (%)\n\n{table}\n")
    print(f"{method}: success rate (%)\n{table}\nwritten {run_dir / 'results.json'}")


if __name__ == "__main__":
    main()
