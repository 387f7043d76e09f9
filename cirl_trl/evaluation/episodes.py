"""Closed-loop episodes of a policy on benchmark pose pairs, in parallel over the cores.

Every episode (a pose pair under a weather) is driven in a town of its own with CoRL2017's
rules: collisions do not end it, the time budget does. Unless ``full_budget``, an episode
also ends once its car can no longer reach the goal in the time left (at full throttle the
whole way), so a failure stops driving early and the success rates are those of the full
budget; what the car would have driven after that is not in its distance, infractions or
route completion. The episodes are cut into jobs of ``job_batches`` times
``envs_per_worker``; each worker process drives whole jobs with its own copy of the policy
(a ``TownBatchEnv`` of ``envs_per_worker`` towns stepped in the process, the policy on the
towns still driving), so the workers never wait for each other. A job's next episode
takes the town of one that has ended, so its batch stays full until the job runs out.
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
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp
from tqdm import tqdm

from cirl_trl.envs.torchrl_env import TownBatchEnv
from cirl_trl.envs.town_env import POLICY_HZ, route_length_m
from cirl_trl.errors import ConfigError
from cirl_trl.evaluation.infractions import (
    INFRACTION_RULES,
    count_infractions,
    driving_score,
    route_completion,
)
from cirl_trl.expert.env import ExpertTownEnv
from cirl_trl.processes import worker_context

CONTACT_KEYS = ("collision_vehicle", "collision_pedestrian", "collision_static")
"""Whether the car touches a vehicle, a pedestrian, something static in a step."""
MEASURED = ("distance_to_goal_m", "time_left_s", "distance_driven_m", *CONTACT_KEYS,
            *(rule.measurement for rule in INFRACTION_RULES.values()))
"""The measurements an episode's result is made of, kept every step."""
INIT_KEY = "is_init"
"""Whether a town's episode begins with this step (torchrl's ``InitTracker`` key)."""
EPISODE_MEANS = ("route_completion", "average_speed_kmh", "driving_score")
"""The figures of an episode that a cell of results gives the mean of."""
JOB_BATCHES = 6
"""Episodes of a worker's job, in batches of its towns, by default: the more, the less of
the job's time is its last episodes' tail (fewer towns than the batch, each step costing
about the policy's and the env's per-step overhead); the fewer, the less a resumed scoring
drives again."""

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


def _drive_job(episodes: Sequence[Mapping[str, Any]], seed: int, towns: int
               ) -> list[dict[str, Any]]:
    """``episodes`` driven in ``towns`` towns, episode ``i`` seeded ``seed + i``, the
    longest routes first: the last to start are the shortest, so the towns end together."""
    config = _WORKER["config"]
    lengths = [route_length_m({**config, **episode}) for episode in episodes]
    order = list(range(len(episodes)))
    if None not in lengths:  # random routes are driven in turn
        order.sort(key=lambda i: -lengths[i])
    first, rest = order[:towns], order[towns:]
    env = make_episode_env(config, [episodes[i] for i in first], _WORKER["transforms"],
                           _WORKER["expert"], _WORKER["full_budget"])
    _towns(env).seed_towns([seed + i for i in first])
    try:
        driven = drive_episodes(env, _WORKER["policy"],
                                more=[(episodes[i], seed + i) for i in rest])
    finally:
        env.close()
    outcomes: list[dict[str, Any]] = [{}] * len(episodes)
    for i, outcome in zip(order, driven, strict=True):
        outcomes[i] = outcome
    return outcomes


def _towns(env: EnvBase) -> TownBatchEnv:
    """The ``TownBatchEnv`` under a scoring env's transforms."""
    return env.base_env if isinstance(env, TransformedEnv) else env  # type: ignore[return-value]


def _journal_signature(episodes: Sequence[Mapping[str, Any]], seed: int, envs_per_worker: int,
                       job: int, expert: bool, full_budget: bool, identity: Mapping[str, Any]
                       ) -> dict[str, Any]:
    listed = json.dumps([dict(e) for e in episodes], sort_keys=True).encode()
    return {"identity": dict(identity), "episodes": hashlib.sha256(listed).hexdigest(),
            "seed": seed, "envs_per_worker": envs_per_worker, "episodes_per_job": job,
            "expert": expert, "full_budget": full_budget,
            # the results of another counting rule are not these
            "infraction_rules": {k: asdict(r) for k, r in INFRACTION_RULES.items()}}


def _read_journal(path: Path, signature: Mapping[str, Any]) -> dict[int, list[dict[str, Any]]]:
    """The jobs a stopped scoring finished, from its journal (a line per job)."""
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
                 identity: Mapping[str, Any] | None = None, full_budget: bool = False,
                 job_batches: int = JOB_BATCHES) -> list[dict[str, Any]]:
    """Drive each of ``episodes`` (config overrides: town, weather, task, pose_index) once.

    Episode ``i`` is seeded with ``seed + i`` whatever the batching, so the results do
    not depend on ``workers`` or ``envs_per_worker``. ``workers=1`` drives in this process.
    A job drives ``job_batches * envs_per_worker`` episodes in at most ``envs_per_worker``
    towns, fewer where that gives every worker one. With ``journal`` (a file), each
    finished job is appended to it, and a rerun with the same episodes, seed, batching and
    ``identity`` (the policy, the env config) drives only the jobs not there yet.
    ``full_budget``: every failure drives its whole time budget (CoRL2017's literal rule)
    instead of ending once its goal is out of reach.

    Returns one result per episode, in order: ``success``, ``steps``, ``distance_km``,
    ``route_completion``, ``average_speed_kmh``, ``driving_score``, ``collided`` (the car
    touched something: NoCrash's failure), ``out_of_reach`` (it ended before its budget,
    the goal out of reach) and the number of infractions of each of
    ``infractions.INFRACTION_KINDS``, counted as CARLA's metrics module counts them, in
    every task (``infractions.corl2017_infractions`` leaves the collisions of the static
    tasks out, as CoRL2017's tables do).
    """
    if workers < 1 or envs_per_worker < 1 or job_batches < 1:
        raise ValueError(f"workers={workers}, envs_per_worker={envs_per_worker} and "
                         f"job_batches={job_batches} must be >= 1")
    # a few episodes are spread over the workers rather than driven in one of them
    share = max(1, math.ceil(len(episodes) / workers))
    envs_per_worker = min(envs_per_worker, share)
    job = min(job_batches * envs_per_worker, max(envs_per_worker, share))
    batches = {start: list(episodes[start:start + job])
               for start in range(0, len(episodes), job)}
    results: dict[int, list[dict[str, Any]]] = {}
    log = None
    if journal is not None:
        journal = Path(journal)
        signature = _journal_signature(episodes, seed, envs_per_worker, job, expert,
                                       full_budget, identity or {})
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
                finished(start, _drive_job(batch, seed + start, envs_per_worker))
        else:
            context = worker_context()
            with ProcessPoolExecutor(min(workers, len(todo)), context, _init_worker,
                                     init) as pool:
                futures = {pool.submit(_drive_job, batch, seed + start, envs_per_worker): start
                           for start, batch in todo.items()}
                for future in as_completed(futures):
                    finished(futures[future], future.result())
    finally:
        bar.close()
        if log is not None:
            log.close()
    return [r for start in sorted(results) for r in results[start]]


def _act(policy: TensorDictModuleBase, td: TensorDictBase, fresh: torch.Tensor
         ) -> TensorDictBase:
    """The policy's outputs, written into ``td``. It acts on every town, the frozen ones
    too (their actions are ignored), because a network's outputs for one town change in
    their last bits with the size of its batch, and a scene's chaos carries that into
    another episode: so each town's are those of a batch of the same size always. The
    ``fresh`` towns' episodes have just begun in them (``is_init``, torchrl's key for it):
    a stateful policy starts their state anew."""
    td.set(INIT_KEY, fresh.unsqueeze(-1).clone())  # the loop clears ``fresh`` in place
    return policy(td)


def episode_steps(reset: TensorDictBase) -> int:
    """Steps that outlast the longest time budget of a batch just reset."""
    return int(_budget_steps(reset).max())


def _budget_steps(reset: TensorDictBase) -> torch.Tensor:
    """Steps that outlast the time budget of each env just reset."""
    return (reset.get("time_left_s").double() * POLICY_HZ).ceil().long() + 1


class _Frames:
    """The measurements of every step and reset, a row each, in tensors that double as
    they fill. A list of each step's own tensors would keep thousands of small ones alive
    among the steps' freed large buffers, and the allocator then gives every step fresh
    memory: 9 GB, and four times slower image transforms, over one job of 48 episodes."""

    def __init__(self, first: TensorDictBase) -> None:
        self._rows = first.select(*MEASURED).unsqueeze(0).expand(
            256, *first.batch_size).clone()
        self._count = 0
        self.append(first)

    def append(self, td: TensorDictBase) -> int:
        """Its measurements as the next row; the row's index."""
        if self._count == self._rows.shape[0]:
            self._rows = torch.cat([self._rows, torch.zeros_like(self._rows)])
        self._rows[self._count] = td.select(*MEASURED)
        self._count += 1
        return self._count - 1

    def episode(self, rows: list[int], town: int) -> TensorDictBase:
        """The rows of one town's episode, in order: (frames,)."""
        return self._rows[torch.tensor(rows), town]


def drive_episodes(env: EnvBase, policy: TensorDictModuleBase,
                   on_step: Callable[[int, torch.Tensor], None] | None = None,
                   more: Sequence[tuple[Mapping[str, Any], int]] = ()
                   ) -> list[dict[str, Any]]:
    """Drive every town of ``env`` (a ``TownBatchEnv``, maybe transformed; just built and
    seeded) to the end of its episode, and each of ``more`` (env overrides and seed) in a
    town whose episode has ended, in turn; the result of each (``_outcome``), the towns'
    first episodes then ``more``'s. ``on_step(step, moved)``, after the reset (step 0) and
    each step: which towns it moved (the others' episodes have ended)."""
    towns = _towns(env)
    td = env.reset()
    shape = td.batch_size
    frames = _Frames(td)  # from the reset on, as CARLA's metrics read them
    rows = [[0] for _ in range(shape[0])]  # the frames of each town's episode
    episode = list(range(shape[0]))  # the episode each town drives
    limit = _budget_steps(td)
    finished = torch.zeros(shape, dtype=torch.bool)
    fresh = torch.ones(shape, dtype=torch.bool)  # whose episode begins with the next step
    steps = torch.zeros(shape, dtype=torch.int64)
    success = torch.zeros(shape, dtype=torch.bool)
    ended: list[tuple[int, list[int], int, bool]] = []  # episode, frames, town, success
    taken = 0  # of more
    if on_step is not None:
        on_step(0, ~finished)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        while not finished.all():
            running = ~finished
            td = env.step(_act(policy, td, fresh))
            fresh.zero_()
            nxt = td.get("next")
            frame = frames.append(nxt)
            steps += running
            if on_step is not None:
                on_step(frame, running)
            done = nxt.get("done").reshape(shape)
            success |= nxt.get("success") & running & done
            # an episode past its budget ends too, done or not
            now_ended = running & (done | (steps >= limit))
            for k in running.nonzero().flatten().tolist():
                rows[k].append(frame)
            finished |= now_ended
            td = step_mdp(td)
            refill = []
            for k in now_ended.nonzero().flatten().tolist():
                ended.append((episode[k], rows[k], k, bool(success[k])))
                if taken < len(more):
                    towns.replace(k, *more[taken])
                    episode[k] = shape[0] + taken
                    taken += 1
                    refill.append(k)
            if refill:
                mask = torch.zeros(shape, dtype=torch.bool)
                mask[refill] = True
                reset = env.reset(TensorDict({"_reset": mask.unsqueeze(-1)}, batch_size=shape))
                # a partial reset's other rows are blank; out of place, as the frames
                # hold the step's tensors
                td.update(torch.where(mask, reset, td.select(*reset.keys(True, True))))
                frame = frames.append(reset)
                limit[refill] = _budget_steps(reset)[refill]
                for k in refill:
                    rows[k] = [frame]
                fresh[refill] = True
                finished[refill] = False
                steps[refill] = 0
                success[refill] = False
    outcomes: list[dict[str, Any]] = [{}] * (shape[0] + len(more))
    for index, frame_rows, k, won in ended:
        outcomes[index] = _outcome(frames.episode(frame_rows, k), won)
    return outcomes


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
