"""Score a policy on the TownBench CoRL2017 suite; writes results.json, results.md, videos/.

    python recipes/evaluate.py policy=autopilot
    python recipes/evaluate.py policy=runs/train_il/<run>/checkpoints/best.pt \\
        conditions=[training] tasks=[straight,one_turn]
    python recipes/evaluate.py policy=runs/train_rl/<run>/checkpoints/actor.pt nocrash=true
    python recipes/evaluate.py policy=runs/train_perception/<run>/checkpoints/perception.pt  # MP
    python recipes/evaluate.py policy=mp_oracle     # MP's rules on the renderer's true labels
    python recipes/evaluate.py policy=... tasks=[navigation,navigation_dynamic] \\
        conditions=[new_town_path2,new_town_weather2,new_path,new_weather2]   # Table 3
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from cirl_trl.benchmark import evaluate, results_markdown
from cirl_trl.benchmark.policies import load_policy, policy_source
from cirl_trl.benchmark.tables import perception_table
from cirl_trl.config import recipe
from cirl_trl.data.demos import file_sha256
from cirl_trl.evaluation.episodes import journaled_steps
from cirl_trl.evaluation.videos import record_episodes, video_episodes


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
@recipe("evaluate")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(1)
    config = OmegaConf.to_container(cfg.env.base_env.config, resolve=True)
    # an actor.pt written before checkpoints recorded its preprocessing uses the env's
    fallback = [hydra.utils.instantiate(cfg.env.transforms[k])
                for k in ("image", "crop") if cfg.env.transforms.get(k) is not None]
    source = policy_source(cfg.policy)  # a word, or a checkpoint file
    if isinstance(source, Path):
        source = Path(hydra.utils.to_absolute_path(str(source)))
    loaded = load_policy(source, config, fallback, cfg.control, cfg.perception_precision)
    policy, transforms, method, expert = (loaded.module, loaded.transforms, loaded.method,
                                          loaded.expert)
    config.update(loaded.env_config)
    weathers = None if cfg.weathers is None else list(cfg.weathers)
    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    # a rerun in the same run directory drives only the episodes not journaled yet
    identity = {"policy": source if isinstance(source, str) else file_sha256(source),
                "config": config,
                # auto's choice, so a resume on another CPU does not mix the two formats
                **({"perception_precision": policy.precision} if method == "mp" else {})}
    journal = run_dir / "episodes.jsonl"
    resumed_steps = journaled_steps(journal)
    start = time.perf_counter()
    results = evaluate(policy, config, list(cfg.conditions), list(cfg.tasks), cfg.poses,
                       transforms, expert, cfg.nocrash, cfg.workers, cfg.envs_per_worker,
                       cfg.seed, weathers=weathers, journal=journal,
                       identity=identity, weathers_per_condition=cfg.weathers_per_condition,
                       full_budget=cfg.full_budget, job_batches=cfg.job_batches)
    wall_s = time.perf_counter() - start
    (run_dir / "results.json").write_text(json.dumps({method: results}, indent=2))
    # env steps driven in this run over its wall time (a resumed scoring's journaled ones apart)
    steps = sum(cell["steps"] for cells in results.values() for cell in cells.values())
    steps -= resumed_steps
    speed = {"steps": steps, "wall_s": round(wall_s, 1), "steps_per_s": round(steps / wall_s, 1),
             "resumed_steps": resumed_steps, "workers": cfg.workers,
             "envs_per_worker": cfg.envs_per_worker}
    (run_dir / "scoring.json").write_text(json.dumps(speed, indent=2) + "\n")
    markdown = results_markdown({method: results}, cfg.nocrash)
    if method == "mp":  # perception quality beside success, where its run measured it
        iou = Path(hydra.utils.to_absolute_path(cfg.policy)).parent.parent / "iou.json"
        if iou.is_file():
            markdown += ("\n\n## MP: mean IoU of its segmentation beside success\n\n"
                         + perception_table(json.loads(iou.read_text()), {method: results})
                         + "\n")
    (run_dir / "results.md").write_text(markdown)
    videos = run_dir / "videos"
    jobs = [(episode, videos / (f"{method}_{condition}_{episode['task']}_pose"
                                f"{episode['pose_index']}_{episode['weather']}.gif"))
            for condition, episode in video_episodes(list(cfg.conditions), list(cfg.tasks),
                                                     cfg.videos.per_condition)]
    if jobs:
        videos.mkdir(exist_ok=True)
    for outcome in record_episodes(policy, config, jobs, transforms, expert, cfg.seed,
                                   cfg.videos.frame_every, cfg.workers):
        print(f"video {outcome['video']}: {'success' if outcome['success'] else 'failure'}, "
              f"{outcome['steps']} steps")
    print(f"{markdown}\n{steps} env steps in {wall_s:.0f} s: {steps / wall_s:.0f} steps/s over "
          f"{cfg.workers} workers\nwritten {run_dir / 'results.json'}, results.md, scoring.json")


if __name__ == "__main__":
    main()
