"""Closed-loop episodes of a policy on benchmark pose pairs, in parallel over the cores.

Every env of a batch drives exactly one episode (a pose pair under a weather) with
CoRL2017's rules: collisions do not end it, the time budget does. torchrl's
``ParallelEnv`` runs one ``TownBatchEnv`` per worker process; the policy runs in this
process on the whole batch.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.envs import Compose, EnvBase, ParallelEnv, Transform, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp
from tqdm import tqdm

from cirl_trl.envs.torchrl_env import TownBatchEnv
from cirl_trl.expert.env import ExpertTownEnv

COLLISION_KEYS = ("collision_vehicle", "collision_pedestrian", "collision_static")


def autopilot_policy() -> TensorDictModule:
    """The privileged autopilot as a policy: it acts with ``ExpertTownEnv``'s expert action."""
    return TensorDictModule(torch.nn.Identity(), in_keys=["expert_action"], out_keys=["action"])


def _make_env(config: dict, episodes: list[dict], expert: bool) -> EnvBase:
    cls = ExpertTownEnv if expert else TownBatchEnv
    return cls(config, num_envs=len(episodes), variations=episodes)


def run_episodes(policy: TensorDictModuleBase, config: Mapping[str, Any],
                 episodes: Sequence[Mapping[str, Any]], transforms: Sequence[Transform] = (),
                 envs_per_worker: int = 8, workers: int = 2, expert: bool = False,
                 seed: int = 0, progress: bool = True) -> list[dict[str, Any]]:
    """Drive each of ``episodes`` (config overrides: town, weather, task, pose_index) once.

    Returns one result per episode, in order: ``success``, ``steps``, ``distance_km``,
    and the number of steps with each kind of collision and with off-road or
    opposite-lane overlap.
    """
    config = {**config, "terminate_on_collision": False}
    per_batch = envs_per_worker * workers
    results: list[dict[str, Any]] = []
    bar = tqdm(total=len(episodes), unit="episode", desc="episodes", disable=not progress)
    for start in range(0, len(episodes), per_batch):
        chunk = [dict(e) for e in episodes[start:start + per_batch]]
        shares = [chunk[w::workers] for w in range(workers) if chunk[w::workers]]
        # workers of one ParallelEnv need the same batch size: pad with repeats
        size = max(len(s) for s in shares)
        shares = [s + s[:1] * (size - len(s)) for s in shares]
        makers = [functools.partial(_make_env, dict(config), s, expert) for s in shares]
        base = (makers[0]() if len(makers) == 1 else ParallelEnv(len(makers), makers))
        # fresh copies: a torchrl transform belongs to one env
        env = (TransformedEnv(base, Compose(*[t.clone() for t in transforms])) if transforms
               else base)
        env.set_seed(seed + start)
        results.extend(_drive(env, policy, shares, len(chunk)))
        env.close()
        bar.update(len(chunk))
    bar.close()
    return results


def _drive(env: EnvBase, policy: TensorDictModuleBase, shares: list[list[dict]],
           count: int) -> list[dict[str, Any]]:
    td = env.reset()
    shape = td.batch_size
    budget = td.get("time_left_s").max().item()
    max_steps = math.ceil(budget * 10) + 1
    finished = torch.zeros(shape, dtype=torch.bool)
    stats = {k: torch.zeros(shape) for k in (*COLLISION_KEYS, "offroad", "opposite_lane",
                                              "distance_m", "steps")}
    success = torch.zeros(shape, dtype=torch.bool)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(max_steps):
            td = env.step(policy(td))
            nxt = td.get("next")
            running = ~finished
            for key in COLLISION_KEYS:
                stats[key] += (nxt.get(key) & running).float()
            stats["offroad"] += ((nxt.get("offroad_fraction") > 0) & running).float()
            stats["opposite_lane"] += ((nxt.get("opposite_lane_fraction") > 0) & running).float()
            stats["distance_m"] += nxt.get("distance_driven_m") * running
            stats["steps"] += running.float()
            done = nxt.get("done").reshape(shape)
            success |= nxt.get("success") & running & done
            finished |= done
            if finished.all():
                break
            td = step_mdp(td)
    # env (w, k) of the batch drove shares[w][k]; put the results back in episode order
    flat = [(w, k) for k in range(len(shares[0])) for w in range(len(shares))]
    results = []
    for w, k in flat[:count]:
        idx = (w, k) if len(shape) == 2 else (k,)
        results.append({
            "success": bool(success[idx]), "steps": int(stats["steps"][idx]),
            "distance_km": float(stats["distance_m"][idx]) / 1000,
            **{key: int(stats[key][idx]) for key in (*COLLISION_KEYS, "offroad",
                                                      "opposite_lane")},
        })
    return results
