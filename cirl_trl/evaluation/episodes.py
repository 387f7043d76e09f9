"""Closed-loop episodes of a policy on benchmark pose pairs, in parallel over the cores.

Every env of a batch drives exactly one episode (a pose pair under a weather) with
CoRL2017's rules: collisions do not end it, the time budget does. Unless ``full_budget``, an
episode also ends once its car can no longer reach the goal in the time left (at full
throttle the whole way), so a failure stops driving early and the success rates are those
of the full budget; what the car would have driven after that is not in its distance,
infractions or route completion. The episodes are cut
into batches of ``envs_per_worker``; each worker process drives whole batches with its
own copy of the policy (a ``TownBatchEnv`` stepped in the process, the policy on the
towns still driving), so the workers never wait for each other.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp
from tqdm import tqdm

from cirl_trl.envs.torchrl_env import TownBatchEnv
from cirl_trl.envs.town_env import POLICY_HZ
from cirl_trl.errors import ConfigError
from cirl_trl.evaluation.infractions import (
    INFRACTION_RULES,
    count_infractions,
    driving_score,
    route_completion,
)
from cirl_trl.expert.env import ExpertTownEnv
from cirl_trl.models.branched import ACTION_DIM
from cirl_trl.processes import worker_context

CONTACT_KEYS = ("collision_vehicle", "collision_pedestrian", "collision_static")
"""Whether the car touches a vehicle, a pedestrian, something static in a step."""
MEASURED = ("distance_to_goal_m", "time_left_s", "distance_driven_m", *CONTACT_KEYS,
            *(rule.measurement for rule in INFRACTION_RULES.values()))
"""The measurements an episode's result is made of, kept every step."""
EPISODE_MEANS = ("route_completion", "average_speed_kmh", "driving_score")
"""The figures of an episode that a cell of results gives the mean of."""

logger = logging.getLogger(__name__)


def autopilot_policy() -> TensorDictModule:
    """The privileged autopilot as a policy: it acts with ``ExpertTownEnv``'s expert action."""
    return TensorDictModule(torch.nn.Identity(), in_keys=["expert_action"], out_keys=["action"])


def make_episode_env(config: Mapping[str, Any], episodes: Sequence[Mapping[str, Any]],
                     transforms: Sequence[Transform] = (), expert: bool = False,
                     full_budget: bool = False) -> EnvBase:
    """One town per episode of ``episodes``, under CoRL2017's rules, with ``transforms``;
    unless ``full_budget``, an episode ends once its goal is out of reach."""
    cls = ExpertTownEnv if expert else TownBatchEnv
    base = cls({**config, "terminate_on_collision": False, "end_out_of_reach": not full_budget},
               num_envs=len(episodes), variations=[dict(e) for e in episodes])
    # fresh copies: a torchrl transform belongs to one env
    return TransformedEnv(base, Compose(*[t.clone() for t in transforms])) if transforms else base


_WORKER: dict[str, Any] = {}
"""What a worker process drives with, set once by ``_init_worker``."""


def _set_worker(policy: TensorDictModuleBase, config: Mapping[str, Any],
                transforms: Sequence[Transform], expert: bool, full_budget: bool) -> None:
    _WORKER.update(policy=policy, config=config, transforms=transforms, expert=expert,
                   full_budget=full_budget)


def _init_worker(*args: Any) -> None:
    torch.set_num_threads(1)  # one process per core
    _set_worker(*args)


def _drive_batch(episodes: Sequence[Mapping[str, Any]], seed: int) -> list[dict[str, Any]]:
    env = make_episode_env(_WORKER["config"], episodes, _WORKER["transforms"],
                           _WORKER["expert"], _WORKER["full_budget"])
    env.set_seed(seed)
    try:
        return drive_episodes(env, _WORKER["policy"])
    finally:
        env.close()


def _journal_signature(episodes: Sequence[Mapping[str, Any]], seed: int, envs_per_worker: int,
                       expert: bool, full_budget: bool, identity: Mapping[str, Any]
                       ) -> dict[str, Any]:
    listed = json.dumps([dict(e) for e in episodes], sort_keys=True).encode()
    return {"identity": dict(identity), "episodes": hashlib.sha256(listed).hexdigest(),
            "seed": seed, "envs_per_worker": envs_per_worker, "expert": expert,
            "full_budget": full_budget,
            # the results of another counting rule are not these
            "infraction_rules": {k: asdict(r) for k, r in INFRACTION_RULES.items()}}


def _read_journal(path: Path, signature: Mapping[str, Any]) -> dict[int, list[dict[str, Any]]]:
    """The batches a stopped scoring finished, from its journal (a line per batch)."""
    if not path.exists():
        return {}
    lines = path.read_text().splitlines()
    if not lines:
        return {}
    saved = json.loads(lines[0])["signature"]
    for key in signature:
        if saved.get(key) != signature[key]:
            raise ConfigError(f"{path} holds the episodes of another scoring: {key}="
                             f"{saved.get(key)!r} there, {signature[key]!r} now; use a new "
                             "run directory")
    done = {}
    for line in lines[1:]:
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:  # the last line, cut short by a kill
            break
        done[entry["start"]] = entry["results"]
    return done


def journaled_steps(path: str | Path) -> int:
    """Env steps of the episodes a scoring's journal holds (0 without one), so a resumed
    scoring's rate counts only what it drives itself."""
    return sum(r["steps"] for batch in _read_journal(Path(path), {}).values() for r in batch)


def run_episodes(policy: TensorDictModuleBase, config: Mapping[str, Any],
                 episodes: Sequence[Mapping[str, Any]], transforms: Sequence[Transform] = (),
                 envs_per_worker: int = 8, workers: int = 2, expert: bool = False,
                 seed: int = 0, progress: bool = True, journal: str | Path | None = None,
                 identity: Mapping[str, Any] | None = None, full_budget: bool = False
                 ) -> list[dict[str, Any]]:
    """Drive each of ``episodes`` (config overrides: town, weather, task, pose_index) once.

    Episode ``i`` is seeded with ``seed + i`` whatever the batching, so the results do
    not depend on ``workers`` or ``envs_per_worker``. ``workers=1`` drives in this process.
    A batch drives at most ``envs_per_worker`` towns, fewer where that gives every worker one.
    With ``journal`` (a file), each finished batch is appended to it, and a rerun with the
    same episodes, seed, batching and ``identity`` (the policy, the env config) drives only
    the batches not there yet. ``full_budget``: every failure drives its whole time budget
    (CoRL2017's literal rule) instead of ending once its goal is out of reach.

    Returns one result per episode, in order: ``success``, ``steps``, ``distance_km``,
    ``route_completion``, ``average_speed_kmh``, ``driving_score``, ``collided`` (the car
    touched something: NoCrash's failure), ``out_of_reach`` (it ended before its budget,
    the goal out of reach) and the number of infractions of each of
    ``infractions.INFRACTION_KINDS``, counted as CARLA's metrics module counts them, in
    every task (``infractions.corl2017_infractions`` leaves the collisions of the static
    tasks out, as CoRL2017's tables do).
    """
    if workers < 1 or envs_per_worker < 1:
        raise ValueError(f"workers={workers} and envs_per_worker={envs_per_worker} must be >= 1")
    # a few episodes are spread over the workers rather than batched in one of them
    envs_per_worker = min(envs_per_worker, max(1, math.ceil(len(episodes) / workers)))
    starts = range(0, len(episodes), envs_per_worker)
    batches = {start: list(episodes[start:start + envs_per_worker]) for start in starts}
    results: dict[int, list[dict[str, Any]]] = {}
    log = None
    if journal is not None:
        journal = Path(journal)
        signature = _journal_signature(episodes, seed, envs_per_worker, expert, full_budget,
                                       identity or {})
        results = {s: r for s, r in _read_journal(journal, signature).items() if s in batches}
        if not results:
            journal.write_text(json.dumps({"signature": signature}) + "\n")
        else:  # drop a last line cut short by a kill
            logger.info("resumed from %s: %d of %d episodes driven before", journal,
                        sum(map(len, results.values())), len(episodes))
            kept = [json.dumps({"signature": signature})] + [
                json.dumps({"start": s, "results": r}) for s, r in sorted(results.items())]
            journal.write_text("\n".join(kept) + "\n")
        log = journal.open("a")
    todo = {start: batch for start, batch in batches.items() if start not in results}
    bar = tqdm(total=len(episodes), initial=len(episodes) - sum(map(len, todo.values())),
               unit="episode", desc="episodes", disable=not progress)

    def finished(start: int, outcome: list[dict[str, Any]]) -> None:
        results[start] = outcome
        if log is not None:
            log.write(json.dumps({"start": start, "results": outcome}) + "\n")
            log.flush()
            os.fsync(log.fileno())
            logger.info("%d of %d episodes driven, journaled in %s",
                        sum(map(len, results.values())), len(episodes), journal)
        bar.update(len(batches[start]))

    init = (policy, dict(config), list(transforms), expert, full_budget)
    try:
        if workers == 1 or len(todo) <= 1:
            _set_worker(*init)
            for start, batch in todo.items():
                finished(start, _drive_batch(batch, seed + start))
        else:
            context = worker_context()
            with ProcessPoolExecutor(min(workers, len(todo)), context, _init_worker,
                                     init) as pool:
                futures = {pool.submit(_drive_batch, batch, seed + start): start
                           for start, batch in todo.items()}
                for future in as_completed(futures):
                    finished(futures[future], future.result())
    finally:
        bar.close()
        if log is not None:
            log.close()
    return [r for start in sorted(results) for r in results[start]]


def _act(policy: TensorDictModuleBase, td: TensorDictBase, running: torch.Tensor
         ) -> TensorDictBase:
    """The policy's outputs for the envs still driving; ended episodes are frozen and
    ignore theirs, so the network skips them (a batch waits for its longest episode).
    Every output is written back (a stateful policy's state as well as the action)."""
    if running.all():
        return policy(td)
    index = running.nonzero(as_tuple=True)
    td.set("action", torch.zeros((*td.batch_size, ACTION_DIM)))
    if index[0].numel():
        out = policy(td[index])
        for key in policy.out_keys:
            value = out.get(key)
            full = (td.get(key) if key in td.keys(include_nested=True)
                    else value.new_zeros((*td.batch_size, *value.shape[1:])))
            full[index] = value
            td.set(key, full)
    return td


def episode_steps(reset: TensorDictBase) -> int:
    """Steps that outlast the longest time budget of a batch just reset."""
    return math.ceil(reset.get("time_left_s").max().item() * POLICY_HZ) + 1


def drive_episodes(env: EnvBase, policy: TensorDictModuleBase,
                   on_step: Callable[[int, torch.Tensor], None] | None = None
                   ) -> list[dict[str, Any]]:
    """Drive every town of ``env`` (just built and seeded) to the end of its episode; the
    result of each (``_outcome``). ``on_step(step, moved)``, after the reset (step 0) and
    each step: which towns it moved (the others' episodes have ended)."""
    td = env.reset()
    shape = td.batch_size
    max_steps = episode_steps(td)
    frames = [td.select(*MEASURED)]  # from the reset on, as CARLA's metrics read them
    finished = torch.zeros(shape, dtype=torch.bool)
    steps = torch.zeros(shape, dtype=torch.int64)
    success = torch.zeros(shape, dtype=torch.bool)
    if on_step is not None:
        on_step(0, ~finished)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(max_steps):
            running = ~finished
            td = env.step(_act(policy, td, running))
            nxt = td.get("next")
            frames.append(nxt.select(*MEASURED))
            steps += running
            if on_step is not None:
                on_step(len(frames) - 1, running)
            done = nxt.get("done").reshape(shape)
            success |= nxt.get("success") & running & done
            finished |= done
            if finished.all():
                break
            td = step_mdp(td)
    measured = torch.stack(frames)  # (frames, envs)
    return [_outcome(measured[:int(steps[k]) + 1, k], bool(success[k]))
            for k in range(shape[0])]


def _outcome(frames: TensorDictBase, success: bool) -> dict[str, Any]:
    """One episode's result from its measurements, a frame per step from the reset on."""
    counts = {kind: count_infractions(frames.get(rule.measurement).numpy(), rule)
              for kind, rule in INFRACTION_RULES.items()}
    # an exact sum: the same whatever the batch the episode was driven in
    distance_km = math.fsum(frames.get("distance_driven_m")[1:].tolist()) / 1000
    time_left_s = frames.get("time_left_s")
    hours = (time_left_s[0] - time_left_s[-1]).item() / 3600
    to_goal_m = frames.get("distance_to_goal_m")
    completion = route_completion(to_goal_m[0].item(), to_goal_m[-1].item())
    return {"success": success, "steps": frames.shape[0] - 1, "distance_km": distance_km,
            "route_completion": completion,
            "average_speed_kmh": distance_km / hours if hours > 0 else 0.0,
            "driving_score": driving_score(completion, counts),
            "collided": any(frames.get(key).any().item() for key in CONTACT_KEYS),
            # a failure that stopped with time left: its goal went out of reach
            "out_of_reach": not success and time_left_s[-1].item() > 0,
            **counts}
