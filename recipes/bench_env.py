"""Measure the world's throughput on one core, print the table and write it as JSON.

    python recipes/bench_env.py
    python recipes/bench_env.py town_steps=1000 collector_frames=2000   # quicker
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from cirl_trl.benchmark.throughput import scoring_town_steps
from cirl_trl.config import recipe
from cirl_trl.envs.throughput import (
    dynamic_town,
    measure_all,
    pin_to_one_core,
    still_fraction,
)
from cirl_trl.envs.town_env import TownEnv
from cirl_trl.models.precision import PRECISIONS, native_precisions

ROWS = (
    ("stock_intersection", "(a) highway-env intersection-v0, continuous, 10 Hz"),
    ("empty_town", "(b) empty town"),
    ("navigation_dynamic", "(c) navigation_dynamic, 20 vehicles + 50 pedestrians"),
    ("navigation_dynamic_collector", "(d) (c) through torchrl Collector, random policy"),
    ("navigation_dynamic_forward", "(c') (c) with the forward camera (88 x 200)"),
)
CAMERA_ROWS = (
    ("camera_top_down", "(g) top-down camera alone, Nav. dynamic views"),
    ("camera_forward", "(h) forward camera alone, 88 x 200, Nav. dynamic views"),
)


@hydra.main(config_path="../conf", config_name="bench_env", version_base="1.3")
@recipe("bench_env")
def main(cfg: DictConfig) -> None:
    core = pin_to_one_core()
    results, rounds = measure_all(cfg.camera.height_px, cfg.camera.width_px, cfg.stock_steps,
                                  cfg.town_steps, cfg.collector_frames, cfg.num_envs,
                                  cfg.camera_frames, cfg.seed, cfg.rounds)
    forward_still = still_fraction(dynamic_town({"kind": "forward"}), 1000, cfg.seed)
    defaults = TownEnv.default_config()
    scoring = {}
    precisions = native_precisions()  # an emulated format is no scoring's choice
    for name, camera in (("top_down", {**defaults["camera"], **cfg.camera}),
                         ("forward", {**defaults["camera"], "kind": "forward"})):
        print(f"measuring scoring_town_steps, {name} camera ...")
        scoring[name] = scoring_town_steps({**defaults, "camera": camera}, cfg.scoring_envs,
                                           cfg.scoring_steps, cfg.seed, precisions)
    stock = np.array(rounds["stock_intersection"])
    ratios = {
        # each round's ratio to the (a) of the same round, their median
        "c_over_a": float(np.median(np.array(rounds["navigation_dynamic"]) / stock)),
        "d_over_c": results["navigation_dynamic_collector"] / results["navigation_dynamic"],
        "c_forward_over_a": float(np.median(np.array(rounds["navigation_dynamic_forward"])
                                            / stock)),
        "forward_over_top_down": results["camera_forward"] / results["camera_top_down"],
        # a scoring batch's town steps per second, as the pipeline steps its towns
        "e_forward_over_a": 1000 / scoring["forward"]["town_step_ms"]
        / results["stock_intersection"],
    }
    print(f"\nsteps/s on one core (core {core}), camera {cfg.camera.height_px} x "
          f"{cfg.camera.width_px}, {platform.processor() or platform.machine()}")
    print("| figure | steps/s |\n|---|---:|")
    for key, label in ROWS:
        print(f"| {label} | {results[key]:,.0f} |")
    print(f"\n(a), (c) and (c') in {cfg.rounds} alternating rounds, each figure their median; "
          "steps/s by round:")
    for key, values in rounds.items():
        print(f"  {key}: {', '.join(f'{v:,.0f}' for v in values)}")
    print(f"(c')'s random actions leave the car standing after {forward_still:.0%} of its "
          "steps (the forward camera keeps a standing car's view of the town)")
    print(f"\n(c) / (a) = {ratios['c_over_a']:.1f}x (target >= 10x); "
          f"(b) = {results['empty_town']:,.0f} (target >= 1,000); "
          f"(d) / (c) = {ratios['d_over_c']:.2f} (target >= 0.85); "
          f"(c') / (a) = {ratios['c_forward_over_a']:.1f}x (target >= 10x)")
    print("\ncamera frames/s on one core (colour image, traffic in view)")
    print("| figure | frames/s |\n|---|---:|")
    for key, label in CAMERA_ROWS:
        print(f"| {label} | {results[key]:,.0f} |")
    print(f"(h) target >= 1,000; (h) / (g) = {ratios['forward_over_top_down']:.2f}")
    print(f"\nscoring, {cfg.scoring_envs} Nav. dynamic towns stepped together for "
          f"{cfg.scoring_steps} steps, ms per town step:")
    print("| figure | ms |\n|---|---:|")
    print(f"| (e) a town step in a scoring worker (TownBatchEnv, CoRL2017's rules) | "
          f"{scoring['top_down']['town_step_ms']:.3f} |")
    print(f"| (f) MP's rules on the true labels | {scoring['top_down']['mp_rules_ms']:.3f} |")
    for p in precisions:
        print(f"| (i) MP's perception, its segmentation net on the camera images, {p} | "
              f"{scoring['top_down'][f'mp_perception_{p}_ms']:.3f} |")
    print(f"| (e') (e) with the forward camera (88 x 200) | "
          f"{scoring['forward']['town_step_ms']:.3f} |")
    print(f"| (f') MP's rules on the forward camera's true labels | "
          f"{scoring['forward']['mp_rules_ms']:.3f} |")
    for p in precisions:
        print(f"| (i') MP's perception on the forward camera's images, {p} | "
              f"{scoring['forward'][f'mp_perception_{p}_ms']:.3f} |")
    skipped = [p for p in PRECISIONS if p not in precisions]
    if skipped:
        print(f"(i), (i') not timed in {', '.join(skipped)}: this CPU has no instructions "
              f"for it (emulated, about 10x slower; EXPERIMENTS E77)")
    print(f"(e) target <= 0.4 ms, (f) target <= 0.2 ms; (e') as town steps/s: "
          f"{1000 / scoring['forward']['town_step_ms']:,.0f} = "
          f"{ratios['e_forward_over_a']:.1f}x (a)")
    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    out = run_dir / cfg.output
    out.write_text(json.dumps({"steps_per_s": results, "rounds_steps_per_s": rounds,
                               "forward_still_fraction": forward_still, "ratios": ratios,
                               "scoring_ms_per_town_step": scoring,
                               "camera": dict(cfg.camera), "num_envs": cfg.num_envs,
                               "core": core}, indent=2))
    print(f"written {out}")


if __name__ == "__main__":
    main()
