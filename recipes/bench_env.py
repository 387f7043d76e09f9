"""Measure the world's throughput on one core, print the table and write it as JSON.

    python recipes/bench_env.py
    python recipes/bench_env.py town_steps=1000 collector_frames=2000   # quicker
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

import hydra
from omegaconf import DictConfig

from cirl_trl.config import recipe
from cirl_trl.envs.throughput import measure_all, pin_to_one_core

ROWS = (
    ("stock_intersection", "(a) highway-env intersection-v0, continuous, 10 Hz"),
    ("empty_town", "(b) empty town"),
    ("navigation_dynamic", "(c) navigation_dynamic, 20 vehicles + 50 pedestrians"),
    ("navigation_dynamic_collector", "(d) (c) through torchrl Collector, random policy"),
)


@hydra.main(config_path="../conf", config_name="bench_env", version_base="1.3")
@recipe("bench_env")
def main(cfg: DictConfig) -> None:
    core = pin_to_one_core()
    results = measure_all(cfg.camera.height_px, cfg.camera.width_px, cfg.stock_steps,
                          cfg.town_steps, cfg.collector_frames, cfg.num_envs, cfg.seed)
    ratios = {
        "c_over_a": results["navigation_dynamic"] / results["stock_intersection"],
        "d_over_c": results["navigation_dynamic_collector"] / results["navigation_dynamic"],
    }
    print(f"\nsteps/s on one core (core {core}), camera {cfg.camera.height_px} x "
          f"{cfg.camera.width_px}, {platform.processor() or platform.machine()}")
    print("| figure | steps/s |\n|---|---:|")
    for key, label in ROWS:
        print(f"| {label} | {results[key]:,.0f} |")
    print(f"\n(c) / (a) = {ratios['c_over_a']:.1f}x (target >= 10x); "
          f"(b) = {results['empty_town']:,.0f} (target >= 1,000); "
          f"(d) / (c) = {ratios['d_over_c']:.2f} (target >= 0.85)")
    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    out = run_dir / cfg.output
    out.write_text(json.dumps({"steps_per_s": results, "ratios": ratios,
                               "camera": dict(cfg.camera), "num_envs": cfg.num_envs,
                               "core": core}, indent=2))
    print(f"written {out}")


if __name__ == "__main__":
    main()
