"""Throughput of scoring: a town step in a scoring worker, MP's rules and its perception.

Both on the towns of one scoring batch (``envs`` episodes of the suite's Nav. dynamic cell
in the training conditions, every weather of it in turn, 20 vehicles and 50 pedestrians
each), stepped together in one ``TownBatchEnv`` under CoRL2017's rules as a scoring worker
steps them. MP's rules drive every car on the true labels, as a scoring of MP with perfect
perception would: the cars drive their routes (at about 16 km/h, standing after 2-3 % of
their steps), so a step costs what a driving policy's does, and a few hundred steps end no
episode. MP's perception, as its scoring runs it (the segmentation net at the default
widths in eval mode, untrained: the cost does not depend on the weights; on the forward
camera also the labels' mapping onto the ground), is timed on the same towns' images, in
each number format asked (``evaluate``'s ``perception_precision``; bench_env asks for those
the CPU computes natively, as bfloat16 emulated is 10x slower and no scoring's choice).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

from torchrl.envs.utils import step_mdp

from cirl_trl.benchmark.suite import suite_episodes
from cirl_trl.evaluation.episodes import make_episode_env
from cirl_trl.models.precision import PRECISIONS
from cirl_trl.modular.policy import ModularPolicy
from cirl_trl.modular.segmentation import SegmentationNet


def scoring_town_steps(config: Mapping[str, Any], envs: int, steps: int, seed: int = 0,
                       precisions: Sequence[str] = tuple(PRECISIONS)) -> dict[str, float]:
    """Milliseconds per town step of the scoring env alone (``town_step_ms``), of MP's
    rules on the renderer's true labels (``mp_rules_ms``) and of MP's perception on the
    camera images (``mp_perception_<precision>_ms``, each of ``precisions``), each per town,
    over ``steps`` steps of ``envs`` towns of ``config`` (a town config, its camera as
    scored)."""
    unknown = [p for p in precisions if p not in PRECISIONS]
    if unknown:
        raise ValueError(f"precisions={list(precisions)!r}: each must be one of "
                         f"{', '.join(PRECISIONS)}")
    episodes = [e for _, _, e in suite_episodes(["training"], ["navigation_dynamic"])][:envs]
    env = make_episode_env({**config, "labels": True}, episodes)
    rules = ModularPolicy(config["camera"])
    net = SegmentationNet().eval()
    perceptions = {p: ModularPolicy(config["camera"], net, precision=p) for p in precisions}
    env.set_seed(seed)
    td = env.reset()
    env_s = rules_s = 0.0
    perception_s = dict.fromkeys(precisions, 0.0)
    try:
        for step in range(steps):
            tick = time.perf_counter()
            td = rules(td)
            rules_s += time.perf_counter() - tick
            for precision, perception in perceptions.items():
                tick = time.perf_counter()
                perception.labels(td)
                perception_s[precision] += time.perf_counter() - tick
            tick = time.perf_counter()
            td = env.step(td)
            env_s += time.perf_counter() - tick
            if td.get(("next", "done")).any():
                raise ValueError(f"scoring_steps={steps}: an episode ended at step {step + 1}, "
                                 f"so at most {step} steps drive every town; use fewer")
            td = step_mdp(td)
    finally:
        env.close()
    town_steps = steps * len(episodes)
    return {"town_step_ms": 1000 * env_s / town_steps, "mp_rules_ms": 1000 * rules_s / town_steps,
            **{f"mp_perception_{p}_ms": 1000 * s / town_steps for p, s in perception_s.items()}}


__all__ = ["scoring_town_steps"]
