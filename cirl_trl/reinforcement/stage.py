"""What the two RL stages (imitative DDPG and the A2C baseline) share: their set-up, the
evaluator of the deterministic policy, the bookkeeping of frames, updates and time with its
evaluation step, the resume check, the saved actor, the summary in ``eval.json``, and the
loop itself (``train_stage``): resume, collect, learn, evaluate and checkpoint, and for an
off-policy stage the next batch collected while this one's updates run (``PolicyCopy``).
What each stage learns from a batch is its ``BatchLearner``."""

from __future__ import annotations

import copy
import functools
import json
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs import Compose, Transform, TransformedEnv
from torchrl.envs.utils import ExplorationType, exploration_type, set_exploration_type
from torchrl.record import VideoRecorder
from torchrl.record.loggers import Logger
from tqdm import tqdm

from cirl_trl.checkpoints import read_checkpoint, save_checkpoint
from cirl_trl.config import check_group, resolve_device
from cirl_trl.envs.torchrl_env import TownBatchEnv, is_town, plain_config
from cirl_trl.envs.town_env import camera_view
from cirl_trl.errors import ConfigError
from cirl_trl.evaluation.episodes import EPISODE_MEANS, episode_steps, run_episodes
from cirl_trl.evaluation.infractions import INFRACTION_KINDS
from cirl_trl.files import atomic_write_text
from cirl_trl.loggers import make_logger
from cirl_trl.models import with_control
from cirl_trl.models.checkpoint import describe_transform
from cirl_trl.reinforcement.collectors import make_collector
from cirl_trl.reinforcement.envs import (
    make_parallel_env,
    make_worker_env,
    probe_specs,
    town_overrides,
)
from cirl_trl.reinforcement.networks import DDPGNetworks
from cirl_trl.transforms import REWARD_TERMS

logger = logging.getLogger(__name__)

HEADLINE_SCORES = ("eval/success_rate", "eval/mean_return")
"""The evaluation figures the progress bar and the job log show (towns, gym envs)."""


@dataclass
class StageSetup:
    """A stage's resolved settings (``cfg.<group>``), env config, each worker's town
    overrides (empty for a gym env; ``town_overrides``) and device."""

    settings: dict[str, Any]
    env_cfg: dict[str, Any]
    overrides: list[dict[str, Any]]
    device: torch.device

    @property
    def batch_frames(self) -> int:
        """Env frames per collected batch: every worker's towns, ``steps_per_batch`` each."""
        towns = sum(o.get("num_envs", 1) for o in self.overrides)  # a gym env: one
        return self.settings["steps_per_batch"] * towns


def setup_stage(cfg: DictConfig, group: str) -> StageSetup:
    """Check ``cfg.<group>`` against its schema, seed torch and pick the device."""
    settings = OmegaConf.to_container(cfg[group], resolve=True)
    check_group(settings, group, f"{group}.")
    env_cfg = OmegaConf.to_container(cfg.env, resolve=True)
    overrides = town_overrides(env_cfg, settings["envs_per_worker"],
                               list(cfg.get("weathers") or []), list(cfg.get("tasks") or []),
                               settings["workers"])
    torch.manual_seed(settings["seed"])
    # An all-zero reward (a car that never moves) sends gradients, squared in Adam, below
    # float32's normal range; denormal arithmetic is several times slower on a CPU.
    torch.set_flush_denormal(True)
    return StageSetup(settings, env_cfg, overrides, resolve_device(cfg.get("device", "cpu")))


def linear_to_zero(total: int) -> Callable[[int], float]:
    """A ``LambdaLR`` factor falling linearly from 1 to 0 over ``total`` steps."""
    return lambda step: max(0.0, 1.0 - step / max(total, 1))


def eval_transforms(env_cfg: Mapping[str, Any], nets: DDPGNetworks,
                    names: tuple[str, ...] = ("image", "crop")) -> list[Transform]:
    """The configured transforms ``names`` plus the frozen encoder: the observations the
    networks read, on a scoring env or on stored demonstrations."""
    transforms = [instantiate(env_cfg["transforms"][k]) for k in names
                  if env_cfg["transforms"].get(k) is not None]
    return transforms + ([nets.encoder] if nets.encoder is not None else [])


class Evaluator:
    """Scores the deterministic actor: towns on fixed routes, gym envs by mean return.

    ``settings``: the stage's group with ``eval`` and ``workers`` (``cfg.rl`` or ``cfg.a2c``);
    ``nets``: reads ``.actor`` (acts), ``.critic`` (its device) and ``.encoder``;
    ``control``: the agent the actor drives as (``models/control.py``)."""

    def __init__(self, env_cfg: dict, nets: DDPGNetworks, settings: Mapping[str, Any],
                 control: str = "raw") -> None:
        self.env_cfg, self.nets, self.settings = env_cfg, nets, settings
        self.town = is_town(env_cfg)
        self.control = control

    def _cpu_actor(self) -> TensorDictModuleBase:
        # episodes run on the CPU, in worker processes: a copy there of a GPU actor
        on_cpu = next(self.nets.critic.parameters()).device.type == "cpu"
        actor = self.nets.actor if on_cpu else copy.deepcopy(self.nets.actor).cpu()
        return with_control(actor, self.control)

    def __call__(self, seed: int) -> dict[str, float]:
        actor = self._cpu_actor()
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self._town(actor, seed) if self.town else self._gym(actor, seed)

    def video(self, metrics_logger: Logger, frames: int, seed: int) -> None:
        """One episode of the first evaluation route, through torchrl's ``VideoRecorder``
        to ``metrics_logger`` (``eval/video`` at step ``frames``); towns only."""
        if not self.town:
            return
        ev = self.settings["eval"]
        config = {**plain_config(self.env_cfg["base_env"]["config"]), "town": "town1",
                  "task": ev["tasks"][0], "pose_index": ev["poses"][0],
                  "weather": ev["weather"], "terminate_on_collision": False}
        recorder = VideoRecorder(metrics_logger, tag="eval/video", in_keys=["image"],
                                 skip=ev["video_frame_every"])
        env = TransformedEnv(TownBatchEnv(config, num_envs=1), Compose(
            recorder, *eval_transforms(self.env_cfg, self.nets)))
        env.set_seed(seed)
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            steps = episode_steps(env.reset())
            env.rollout(steps, self._cpu_actor(), break_when_any_done=True)
        recorder.dump(step=frames)
        env.close()

    def _town(self, actor: TensorDictModuleBase, seed: int) -> dict[str, float]:
        ev = self.settings["eval"]
        config = {**plain_config(self.env_cfg["base_env"]["config"]), "town": "town1"}
        episodes = [{"task": t, "pose_index": p, "weather": ev["weather"]}
                    for t in ev["tasks"] for p in ev["poses"]]
        workers = self.settings["workers"]
        results = run_episodes(actor, config, episodes, eval_transforms(self.env_cfg, self.nets),
                               envs_per_worker=math.ceil(len(episodes) / workers),
                               workers=workers, seed=seed, progress=False)
        metrics = {"eval/success_rate": sum(r["success"] for r in results) / len(results)}
        for task in ev["tasks"]:
            mine = [r for r, e in zip(results, episodes, strict=True) if e["task"] == task]
            metrics[f"eval/success_rate/{task}"] = sum(r["success"] for r in mine) / len(mine)
        metrics["eval/distance_km"] = sum(r["distance_km"] for r in results)
        for key in EPISODE_MEANS:
            metrics[f"eval/{key}"] = sum(r[key] for r in results) / len(results)
        for kind in INFRACTION_KINDS:
            metrics[f"eval/{kind}_infractions"] = float(sum(r[kind] for r in results))
        return metrics

    def _gym(self, actor: TensorDictModuleBase, seed: int) -> dict[str, float]:
        env = probe_specs(self.env_cfg, {})
        env.set_seed(seed)
        returns = []
        for _ in range(self.settings["eval"]["episodes"]):
            rollout = env.rollout(100_000, actor, break_when_any_done=True)
            returns.append(rollout.get(("next", "reward")).sum().item())
        env.close()
        return {"eval/mean_return": sum(returns) / len(returns)}


def batch_metrics(batch: TensorDictBase) -> dict[str, float]:
    """Reward terms and episode ends of a collected batch, for the log."""
    metrics = {"train/reward": batch.get(("next", "reward")).mean().item()}
    terms = batch.get(("next", "reward_terms"), None)
    if terms is not None:
        for name in REWARD_TERMS:
            metrics[f"reward/{name}"] = terms.get(name).mean().item()
    done = batch.get(("next", "done")).reshape(-1)
    success = batch.get(("next", "success"), None)
    if success is not None and done.any():
        metrics["train/episode_success"] = success.reshape(-1)[done].float().mean().item()
    return metrics


@dataclass
class StageProgress:
    """A stage's frames, updates and evaluation history (all runs in the run directory),
    and this run's share of them and where its time went."""

    frames: int = 0
    updates: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    frames_this_run: int = 0
    updates_this_run: int = 0
    timings: dict[str, float] = field(
        default_factory=lambda: {"collect_s": 0.0, "update_s": 0.0, "eval_s": 0.0})
    started: float = field(default_factory=time.perf_counter)

    def restore(self, state: Mapping[str, Any]) -> None:
        """Go on from a resumable checkpoint written with ``state()`` (the RNG too)."""
        self.frames, self.updates = state["frames"], state["updates"]
        self.history = state["history"]
        torch.set_rng_state(state["torch_rng"])
        logger.info("resumed at %d frames and %d updates (%d evaluations so far)",
                    self.frames, self.updates, len(self.history))

    def state(self) -> dict[str, Any]:
        """The entries of a resumable checkpoint that ``restore`` reads."""
        return {"frames": self.frames, "updates": self.updates, "history": self.history,
                "torch_rng": torch.get_rng_state()}

    def collected(self, frames: int) -> None:
        self.frames += frames
        self.frames_this_run += frames

    def updated(self, count: int) -> None:
        self.updates += count
        self.updates_this_run += count

    def time_metrics(self) -> dict[str, float]:
        """Where this run's time went, for the log's ``time/`` group."""
        out = {f"time/{k}": v for k, v in self.timings.items()}
        if self.timings["collect_s"]:
            out["time/env_frames_per_s"] = self.frames_this_run / self.timings["collect_s"]
        if self.timings["update_s"]:
            out["time/updates_per_s"] = self.updates_this_run / self.timings["update_s"]
        return out

    def evaluate(self, evaluator: Evaluator, metrics_logger: Logger,
                 settings: Mapping[str, Any], bar: tqdm | None = None) -> dict[str, float]:
        """Score the policy now, add it to the history, log it with the times (and a video
        with ``eval.video``), show it on the progress bar."""
        tick = time.perf_counter()
        scores = evaluator(settings["seed"])
        self.timings["eval_s"] += time.perf_counter() - tick
        self.history.append({"frames": self.frames, "updates": self.updates, **scores})
        for key, value in {**scores, **self.time_metrics()}.items():
            metrics_logger.log_scalar(key, value, step=self.frames)
        if settings["eval"]["video"]:
            evaluator.video(metrics_logger, self.frames, settings["seed"])
        headline = {k.split("/")[-1]: round(v, 3) for k, v in scores.items()
                    if k in HEADLINE_SCORES}
        logger.info("evaluation at %d frames: %s", self.frames,
                    ", ".join(f"{k} {v}" for k, v in headline.items()))
        if bar is not None:
            bar.set_postfix(headline)
        return scores

    def write_summary(self, run_dir: Path, method: str, town: bool) -> dict[str, Any]:
        """The run's figures, written to ``run_dir/eval.json``: the last evaluation, the
        counts, the speeds."""
        wall_s = time.perf_counter() - self.started
        final = self.history[-1] if self.history else {}
        collect_s, update_s = self.timings["collect_s"], self.timings["update_s"]
        summary = {
            "method": method,
            "metric": "success_rate" if town else "mean_return",
            "value": final.get("eval/success_rate", final.get("eval/mean_return")),
            "frames": self.frames, "updates": self.updates, "wall_time_s": wall_s,
            "frames_this_run": self.frames_this_run, "updates_this_run": self.updates_this_run,
            "frames_per_s": self.frames_this_run / wall_s if self.frames_this_run else None,
            "env_frames_per_s": self.frames_this_run / collect_s if collect_s else None,
            "updates_per_s": self.updates_this_run / update_s if update_s else None,
            **self.timings, "history": self.history,
        }
        atomic_write_text(run_dir / "eval.json", json.dumps(summary, indent=2))
        value = summary["value"]
        logger.info("%s finished at %d frames and %d updates: %s %s; this run %d frames in "
                    "%.0f s; summary in %s", method, self.frames, self.updates,
                    summary["metric"], value if value is None else round(value, 3),
                    self.frames_this_run, wall_s, run_dir / "eval.json")
        return summary


def finished_summary(run_dir: Path, frames: int, total: int) -> dict[str, Any] | None:
    """A finished run's ``eval.json`` (it keeps the figures of the runs that did the work),
    with nothing done this run; ``None`` while frames are left or no summary was written."""
    path = run_dir / "eval.json"
    if frames < total or not path.exists():
        return None
    logger.info("%s: this run finished before (%d of %d frames), nothing is left to train",
                path, frames, total)
    return {**json.loads(path.read_text()), "frames_this_run": 0, "updates_this_run": 0}


def _first_difference(saved: Any, wanted: Any, key: str) -> tuple[str, Any, Any] | None:
    """The first nested key where two settings differ, with both values."""
    if isinstance(saved, Mapping) and isinstance(wanted, Mapping):
        for k in sorted(set(saved) | set(wanted), key=str):
            found = _first_difference(saved.get(k), wanted.get(k), f"{key}.{k}")
            if found:
                return found
        return None
    return None if saved == wanted else (key, saved, wanted)


def check_resume(state: Mapping[str, Any], wanted: Mapping[str, Any], path: Path) -> None:
    """A checkpoint's run signature must be ``wanted``: else name the first difference."""
    saved = state["signature"]
    for key in wanted:
        found = _first_difference(saved.get(key), wanted[key], key)
        if found:
            raise ConfigError(f"{path} was written by another run: {found[0]}={found[1]!r} "
                              f"there, {found[2]!r} now; use a new run directory")


def save_policy(run_dir: Path, nets: DDPGNetworks, cfg: DictConfig, frames: int,
                method: str) -> None:
    """The town actor as an actor checkpoint: ``recipes/evaluate.py policy=...`` scores it
    and labels its results ``method``."""
    if nets.net is None:
        return
    preprocess = {k: describe_transform(instantiate(cfg.env.transforms[k]))
                  for k in ("image", "crop") if cfg.env.transforms.get(k) is not None}
    camera = OmegaConf.to_container(cfg.env.base_env.config.camera, resolve=True)
    save_checkpoint(run_dir / "checkpoints" / "actor.pt", {
        "model_config": nets.net.config, "state_dict": nets.net.state_dict(),
        "preprocess": preprocess, "camera": camera_view(camera), "method": method,
        "frames": frames})


class BatchLearner(Protocol):
    """What a stage learns from each collected batch, and the state it resumes from."""

    def collected(self, batch: TensorDictBase, run: StageProgress) -> None:
        """What the collecting policy keeps of ``batch`` (its frames already counted in
        ``run``; the exploration's schedule, say), before the next batch is collected."""

    def learn(self, batch: TensorDictBase, run: StageProgress) -> dict[str, float]:
        """Learn from ``batch`` (its frames already counted in ``run``), counting the
        updates in ``run``; the figures to log at this step."""

    def checkpoint_state(self, checkpoints: Path, frames: int) -> dict[str, Any]:
        """The entries of the resumable checkpoint about to be written in ``checkpoints``
        (anything too big for it written beside it first)."""

    def checkpoint_written(self, checkpoints: Path, state: Mapping[str, Any]) -> None:
        """The checkpoint holding ``state`` is on disk: what it no longer names can go."""

    def resume(self, state: Mapping[str, Any], checkpoints: Path) -> None:
        """Go on from a checkpoint holding what ``checkpoint_state`` gave."""


@dataclass
class StagePlan:
    """What the loop needs to know of its stage: ``name`` (``ddpg``, ``a2c``: the log's
    experiment and the progress bar), the ``method`` its results are labelled, the ``kind``
    stamped on its checkpoint, the ``signature`` a resume must match, its budget, and
    whether the untrained policy is scored first (a curve from scratch starts there)."""

    name: str
    method: str
    kind: str
    signature: dict[str, Any]
    total_frames: int
    evaluate_first: bool = False


class PolicyCopy:
    """The collecting policy's own copy of the learner's ``actor``, so that the next batch
    can be collected (in a thread) while this one's updates run: ``sync()``, called while
    the learner is idle, gives the copy the learner's weights. The collector then drives
    weights one batch behind the learner's, always the same ones, so a seed's run is the
    same run whatever the threads' timing."""

    def __init__(self, actor: nn.Module) -> None:
        self.actor = copy.deepcopy(actor).requires_grad_(False)
        self._learned = TensorDict.from_module(actor)
        self._copied = TensorDict.from_module(self.actor)

    @torch.no_grad()
    def sync(self) -> None:
        self._copied.update_(self._learned)


def train_stage(cfg: DictConfig, setup: StageSetup, run_dir: Path, plan: StagePlan,
                learner: BatchLearner, policy: TensorDictModuleBase,
                extra_transforms: Sequence[Transform], evaluator: Evaluator,
                scoring: DDPGNetworks, progress: bool = True,
                policy_copy: PolicyCopy | None = None) -> dict[str, Any]:
    """The RL stages' loop: resume from ``run_dir/checkpoints/last.pt`` if it is there;
    collect with ``policy`` through torchrl's collectors (``extra_transforms`` after each
    env's own), hand each batch to ``learner``; every ``eval.every_frames`` and at the end
    score with ``evaluator``, write the checkpoint and ``scoring``'s actor. Returns the
    summary also written to ``run_dir/eval.json``.

    With ``policy_copy`` (``policy`` drives its actor) the next batch is collected while
    this one's updates run, by the weights from before them; after an evaluation (and so
    after a resume) the first batch is collected by the weights just evaluated. The
    summary's ``collect_s`` is then the time spent waiting for a batch."""
    settings, env_cfg, total = setup.settings, setup.env_cfg, plan.total_frames
    state_path = run_dir / "checkpoints" / "last.pt"
    logger.info("%s for %s in %s: %d frames, workers=%d, device=%s", plan.name, plan.method,
                run_dir, total, settings["workers"], setup.device)
    run = StageProgress()
    if state_path.exists():
        state = read_checkpoint(state_path, plan.kind)
        check_resume(state, plan.signature, state_path)
        learner.resume(state, state_path.parent)
        run.restore(state)
    finished = finished_summary(run_dir, run.frames, total)
    if finished is not None:
        return finished
    metrics_logger = make_logger(cfg.get("logger"), run_dir, plan.name)
    if plan.evaluate_first and not run.history:
        run.evaluate(evaluator, metrics_logger, settings)
    remaining = total - run.frames
    if remaining > 0:
        batch_frames = setup.batch_frames
        extra = list(extra_transforms)
        collector = make_collector(
            cfg.get("collector") or {"backend": "local"},
            functools.partial(make_worker_env, env_cfg, setup.overrides, extra),
            functools.partial(make_parallel_env, env_cfg, setup.overrides, extra),
            policy, batch_frames, math.ceil(remaining / batch_frames) * batch_frames,
            setup.device, settings["seed"] + run.frames)
        bar = tqdm(total=total, initial=run.frames, unit="frame",
                   desc=f"{plan.name} ({plan.method})", disable=not progress)
        every = settings["eval"]["every_frames"]
        next_eval = (run.frames // every + 1) * every
        batches = iter(collector)
        # the collector steps in a thread of its own, so that with policy_copy a batch is
        # collected while the last one's updates run; else the loop waits for each batch
        pool = ThreadPoolExecutor(1, thread_name_prefix="collector")

        def collect_next() -> Future:
            """The next batch, collected in the pool's thread by the learner's weights now
            (torchrl's remote collectors take weights from the first batch on)."""
            if policy_copy:
                policy_copy.sync()
            if run.frames_this_run:
                collector.update_policy_weights_()
            return pool.submit(next, batches, None)

        # the collector's rollouts and DDPGLoss each set torchrl's process-wide exploration
        # type while they run; from two threads their saves and restores interleave, so
        # the type this stage found is put back when it ends (else the next run in this
        # process, A2C's for one, would start under another)
        with set_exploration_type(exploration_type()):
            pending: Future | None = collect_next()
            tick = time.perf_counter()
            try:
                while (batch := pending.result()) is not None:
                    run.timings["collect_s"] += time.perf_counter() - tick
                    run.collected(batch.numel())
                    learner.collected(batch, run)
                    due = run.frames >= next_eval or run.frames >= total
                    pending = None
                    if policy_copy and not due:
                        pending = collect_next()
                    tick = time.perf_counter()
                    metrics = learner.learn(batch, run)
                    run.timings["update_s"] += time.perf_counter() - tick
                    for key, value in {**metrics, **batch_metrics(batch)}.items():
                        metrics_logger.log_scalar(key, value, step=run.frames)
                    bar.update(batch.numel())
                    if due:
                        run.evaluate(evaluator, metrics_logger, settings, bar)
                        next_eval += every
                        state = learner.checkpoint_state(state_path.parent, run.frames)
                        save_checkpoint(state_path, {**state, **run.state(),
                                                     "signature": plan.signature}, kind=plan.kind)
                        learner.checkpoint_written(state_path.parent, state)
                        save_policy(run_dir, scoring, cfg, run.frames, plan.method)
                        logger.info("checkpoint at %d frames: %s", run.frames, state_path)
                    if run.frames >= total:
                        break
                    if pending is None:
                        pending = collect_next()
                    tick = time.perf_counter()
            finally:
                bar.close()
                pool.shutdown(wait=True)  # a batch being collected ends before its envs do
                collector.shutdown()
    return run.write_summary(run_dir, plan.method, is_town(env_cfg))
