"""The project's config schemas, checked when a recipe starts, and the ``recipe`` decorator.

Each schema (``cirl_trl.schema``) declares its keys once: default, type, allowed values and
a comment. They are stored in Hydra's ConfigStore as ``cirl/<name>`` plain nodes, which the
YAML files under ``conf/`` pull in by their defaults lists (``- /cirl/il@_here_``); the YAML
adds only torchrl's config nodes, the defaults lists and the other options of a group
(``exploration/gymnasium.yaml``, ``preset/quick.yaml``) as changed values.
``check_config`` checks a recipe's composed config against the schemas before anything is
built, so a mistyped override fails in a second with the key, the value and what is
allowed; ``recipe`` turns such plain user mistakes (``errors.RECIPE_ERRORS``) into a
one-line exit instead of a traceback.

The allowed values come from the modules that define them (the envs' names, the models'
controls, the videos' frame limit), so this module sits just above those, and the stages
that check their own groups (the RL stages, perception) import it.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, ListConfig, OmegaConf

from cirl_trl.envs.conditions import ALL_CONDITIONS, CONDITIONS
from cirl_trl.envs.forward_camera import forward_settings_error
from cirl_trl.envs.pose_pairs import POSES_PER_TASK
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.torchrl_env import is_town
from cirl_trl.envs.town_env import TownEnv
from cirl_trl.envs.town_schema import (
    CAMERA_KINDS,
    POSE,
    WEATHER_NAMES,
    CameraSizeSchema,
    TownSchema,
)
from cirl_trl.envs.towns import TOWN_NAMES
from cirl_trl.envs.weathers import TRAIN_WEATHERS
from cirl_trl.errors import RECIPE_ERRORS, ConfigError
from cirl_trl.evaluation.videos import MAX_FRAME_EVERY
from cirl_trl.expert.drive import DRIVERS
from cirl_trl.models import CONTROLS, build_actor
from cirl_trl.models.branched import ACTION_DIM
from cirl_trl.models.precision import PRECISIONS
from cirl_trl.schema import (
    COUNT,
    FINITE,
    OVERRIDES,
    POSITIVE,
    PROBABILITY,
    Allowed,
    above,
    at_least,
    check_values,
    defaults,
    each,
    each_of,
    group,
    key,
    one_of,
    optional,
    per_dimension,
    span,
    up_to,
    within,
)


# -- env (the town's own settings: envs.town_schema) -------------------------------------
@dataclass
class CropSchema:
    """``env.transforms.crop``: CropResize's rows, columns and output size."""

    top: int = key(0, COUNT)
    left: int = key(0, COUNT)
    height: int = key(64, POSITIVE)
    width: int = key(96, POSITIVE)
    # resize after the crop (model=cil_paper: 88 x 200)
    out_height: int | None = key(None, optional(POSITIVE))
    out_width: int | None = key(None, optional(POSITIVE))


# -- data --------------------------------------------------------------------------------
@dataclass
class DataSchema:
    path: str = key("data/demos")  # the data set directory, relative to where you run it
    # size in frames at 10 fps (2.8 h; the paper: 14 h = 504,000)...
    frames: int | None = key(100_000, optional(POSITIVE))
    # ...or in hours of driving (then set frames: null)
    hours: float | None = key(None, optional(above(0.0)))


@dataclass
class CollectionSchema:
    workers: int = key(2, POSITIVE)  # processes: one per core
    envs_per_worker: int = key(4, POSITIVE)  # towns stepped together in each process
    steps_per_batch: int = key(50, POSITIVE)  # policy steps per env between two writes
    seed: int = key(0)


@dataclass
class PerturbationSchema:
    fraction: float = key(0.15, PROBABILITY)  # of the driving time
    duration_s: list[float] = key([0.5, 2.0], span(above(0.0)))
    peak_steer: list[float] = key([0.2, 0.6], span(within(0.0, 1.0)))


@dataclass
class StopsSchema:
    every_s: float = key(0.0, COUNT)  # mean driving time between two [s]; 0: none
    hold_s: list[float] = key([0.5, 3.0], span(above(0.0)))  # standing time before the release
    min_speed_kmh: float = key(10.0, COUNT)  # only stops from driving


@dataclass
class CollectDemosSchema:
    """``conf/collect_demos.yaml``."""

    data: DataSchema = group(DataSchema)
    collection: CollectionSchema = group(CollectionSchema)
    town: str = key("town1", one_of(TOWN_NAMES))  # demonstrations come from the training town only
    # CoRL2017's training weathers
    weathers: list[str] = key(list(TRAIN_WEATHERS), each_of(WEATHER_NAMES))
    # random routes, without and with traffic
    tasks: list[str] = key(["navigation", "navigation_dynamic"], each_of(TASK_NAMES))
    # CIL-style noise injection on the steer
    perturbation: PerturbationSchema = group(PerturbationSchema)
    # induced stops, so the data has starts from rest (EXPERIMENTS E13)
    stops: StopsSchema = group(StopsSchema)


# -- imitation ---------------------------------------------------------------------------
@dataclass
class LossWeightsSchema:
    steer: float = key(0.5, COUNT)
    throttle: float = key(0.45, COUNT)
    brake: float = key(0.05, COUNT)
    speed: float = key(0.05, COUNT)


@dataclass
class AugmentSchema:
    enabled: bool = key(True)
    probability: float = key(0.8, within(0.0, 1.0))
    brightness: float = key(0.3, within(0.0, 1.0))
    contrast: float = key(0.3, within(0.0, 1.0))
    colour: float = key(0.15, within(0.0, 1.0))
    noise_std: float = key(0.02, within(0.0, 1.0))


@dataclass
class ILSchema:
    """``il``: the imitation stage."""

    # optimiser steps (6,000 under-trained: issue 15, EXPERIMENTS E2)
    steps: int = key(20_000, POSITIVE)
    batch_size: int = key(120, POSITIVE)  # CIL: 120
    # command: each command equally likely (EXPERIMENTS E2) | uniform
    sampling: str = key("command", one_of(("uniform", "command")))
    # within each command, this share of a batch is frames where the expert brakes (null: as
    # they come, ~1 in 10; EXPERIMENTS E23)
    brake_share: float | None = key(None, optional(PROBABILITY))
    lr: float = key(0.0002, above(0.0))  # Adam, CIL: 0.0002 (0.0004 drives worse, E64)
    weight_decay: float = key(0.0, COUNT)
    lr_decay_steps: int = key(8000, POSITIVE)  # CIL halves the learning rate every 50,000 steps
    lr_decay_factor: float = key(0.5, up_to(1))
    # an exponential moving average of the weights, this decay per step, is what is validated,
    # kept as best.pt and shipped (null: the weights as trained; CIL's); EXPERIMENTS E65
    ema_decay: float | None = key(0.999, optional(PROBABILITY))
    # the training step's forward and loss under autocast in this format; validation in
    # float32. bfloat16: the network step 1.3x faster here, the stage no faster, as its batch
    # thread shares the 2 cores (EXPERIMENTS E70)
    precision: str = key("float32", one_of(tuple(PRECISIONS)))
    # CIL's weighted L2: steer 0.5, gas 0.45, brake 0.05 (+ speed)
    loss_weights: LossWeightsSchema = group(LossWeightsSchema)
    exclude_perturbed: bool = key(True)  # leave the steps under noise injection out, as CIL
    validation_fraction: float = key(0.1, PROBABILITY)  # of the episodes
    # which episodes are held out; apart from seed, so seeds share one split
    split_seed: int = key(0)
    max_validation_frames: int = key(4000, POSITIVE)
    eval_every_steps: int = key(500, POSITIVE)
    log_every_steps: int = key(50, POSITIVE)
    seed: int = key(0)
    # a NaN/Inf loss or gradient: stop naming the step | skip the batch
    nonfinite: str = key("stop", one_of(("stop", "skip")))
    # photometric augmentation, for weathers never seen
    augment: AugmentSchema = group(AugmentSchema)


# -- reinforcement -----------------------------------------------------------------------
@dataclass
class LossSchema:
    gamma: float = key(0.9, PROBABILITY)  # the paper's discount


@dataclass
class TargetUpdaterSchema:
    # DDPG's soft target update
    tau: float = key(0.001, up_to(1))


@dataclass
class OptimizerSchema:
    lr: float = key(1e-3, above(0.0))


@dataclass
class StorageSchema:
    # transitions; frozen encoder: ~1.1 KB each (features, not images)
    max_size: int = key(300_000, POSITIVE)


@dataclass
class ReplayBufferSchema:
    batch_size: int = key(256, POSITIVE)
    storage: StorageSchema = group(StorageSchema)


@dataclass
class DemoReplaySchema:
    enabled: bool = key(False)
    data_path: str = key("data/demos")
    priority_eps: float = key(0.001, above(0.0))  # every transition's priority floor
    demo_bonus: float = key(1.0, COUNT)  # extra priority of a demonstration (DDPGfD's epsilon_D)


@dataclass
class RLEvalSchema:
    every_frames: int = key(25_000, POSITIVE)  # and at the end
    # pose pairs of each task, in the training town
    poses: list[int] = key([0, 1, 2, 3, 4, 5], each(POSE))
    tasks: list[str] = key(["straight", "one_turn"], each_of(TASK_NAMES))
    weather: str = key("ClearNoon", one_of(WEATHER_NAMES))
    episodes: int = key(10, POSITIVE)  # gym envs: episodes per evaluation
    # towns: one episode of the first route per evaluation, through torchrl's VideoRecorder to
    # the logger (eval/video)
    video: bool = key(False)
    video_frame_every: int = key(2, POSITIVE)  # one frame in this many steps


@dataclass
class ExplorationSchema:
    """``rl.exploration``: the OU noise (``reinforcement.exploration.ou_exploration``)."""

    mu: Any = key([0.0, 0.15, 0.0], per_dimension(FINITE))
    # the paper's steer sigma is 0.02: too little for the critic to learn what the steer does,
    # so its slope says "left" nearly everywhere and the actor drifts left (EXPERIMENTS E59, E61)
    sigma: Any = key([0.06, 0.05, 0.0], per_dimension(at_least(0)))
    # pull towards mu per step
    theta: float = key(0.15, up_to(1))
    x0: Any = key(0.0, per_dimension(FINITE))  # the process's value at each episode start


@dataclass
class RLSchema:
    """``rl``: the imitative DDPG stage (torchrl's nodes checked for the keys used here)."""

    # env steps (the paper: 0.3M simulation steps, 12 h at 10 fps; here 0.3M scored no better
    # than 0.1M, EXPERIMENTS E25)
    total_frames: int = key(100_000, POSITIVE)
    # the run drives total_frames x this (+ablation=more_steps: 5/3)
    frames_factor: float = key(1.0, up_to(100))
    warmup_frames: int = key(2000, COUNT)  # collected before the first update
    # collected before the actor's first update: until then only the critic learns, so an
    # untrained critic cannot drag the actor away from the imitation policy (not in the paper;
    # 0: off)
    critic_warmup_frames: int = key(20_000, COUNT)
    # the actor's loss also pulls it towards the imitation actor it started from (TD3+BC-style,
    # x mean |Q|; init=il only; not in the paper: 0; EXPERIMENTS E8, E10)
    anchor_weight: float = key(4.0, COUNT)
    # the anchor's pull on steer, throttle, brake (x anchor_weight)
    anchor_action_weights: list[float] = key([1.0, 1.0, 1.0], Allowed(
        lambda v: len(v) == 3 and all(COUNT.test(x) for x in v),
        "3 numbers >= 0 (steer, throttle, brake)"))
    # gradient updates per collected env frame (x batch 256: 64 samples per frame; 100k frames
    # -> 25k updates)
    updates_per_frame: float = key(0.25, up_to(64))
    # frozen: imitation encoder in the env pipeline | finetune: train all
    encoder: str = key("frozen", one_of(("frozen", "finetune")))
    # init=il: the collector and the evaluations drive the actor through CIL's agent rules, as
    # scoring does (models/control.py) | raw; init=scratch drives raw (its speed head is never
    # trained)
    control: str = key("cil", one_of(CONTROLS))
    critic_cells: list[int] = key([256, 256], each(POSITIVE))  # hidden widths of the critic head
    # env processes; one is stepped in the learner's process, in the collector's thread (with
    # collect_during_updates beside the updates; in a process of its own no faster, E84)
    workers: int = key(1, POSITIVE)
    envs_per_worker: int = key(16, POSITIVE)  # towns stepped together in each process
    steps_per_batch: int = key(5, POSITIVE)  # env steps per env between two rounds of updates
    # true: the next batch is collected while this one's updates run, by the actor's weights
    # from before them (one batch behind, the same ones whatever the timing): with one env
    # process 0.81-0.82 of the serial stage's time, probe mean 96.5 over three seeds against
    # the serial 94.1 (EXPERIMENTS E80; with two processes no faster) | false: collect, then
    # update
    collect_during_updates: bool = key(True)
    seed: int = key(0)
    # a NaN/Inf loss or gradient: stop naming the update | skip it
    nonfinite: str = key("stop", one_of(("stop", "skip")))
    # the replay buffer is saved with every checkpoint, so a resumed run goes on with it (frozen
    # encoder: ~1.1 KB a transition)
    checkpoint_replay: bool = key(True)
    loss: LossSchema = group(LossSchema)
    target_net_updater: TargetUpdaterSchema = group(TargetUpdaterSchema)
    # the paper: 1e-5, which drove the actor off the imitation policy within ~2k updates
    # before the anchor and the critic warm-up (EXPERIMENTS E0) and still costs 3.6 points with
    # them (E74); 3e-6 gained on the suite over 1e-6 from two imitation draws (E73)
    actor_optimizer: OptimizerSchema = group(OptimizerSchema, lr=3.0e-6)
    critic_optimizer: OptimizerSchema = group(OptimizerSchema, lr=1.0e-3)
    # linear: learning rates fall linearly to 0 over the run | none
    lr_decay: str = key("linear", one_of(("linear", "none")))
    replay_buffer: ReplayBufferSchema = group(ReplayBufferSchema)
    # the DDPGfD ablation: +ablation=demo_replay
    demo_replay: DemoReplaySchema = group(DemoReplaySchema)
    eval: RLEvalSchema = group(RLEvalSchema)
    exploration: ExplorationSchema = group(ExplorationSchema)


@dataclass
class ValueEstimatorSchema:
    gamma: float = key(0.9, PROBABILITY)  # CIRL's discount (as the DDPG rows), not A3C's 0.99
    lmbda: float = key(0.95, within(0.0, 1.0))  # GAE's lambda (1: the n-step return of the batch)


@dataclass
class A2CLossSchema:
    entropy_coeff: float = key(0.01, COUNT)  # A3C's entropy bonus
    # the value loss's weight in the shared encoder's gradient
    critic_coeff: float = key(0.5, above(0.0))


@dataclass
class A2CSchema:
    """``a2c``: the A2C ("RL (A3C)") baseline (torchrl's nodes checked for the keys used)."""

    # env steps: ~16 min on 2 cores (~155 frames/s of collection and updates, BENCHMARKS.md);
    # the paper's A3C: 10M. Raise it and rerun in the run directory to extend a run
    total_frames: int = key(120_000, POSITIVE)
    workers: int = key(2, POSITIVE)  # env processes (one per core)
    # towns stepped together in each process: 16 envs in all
    envs_per_worker: int = key(8, POSITIVE)
    # env steps per env between two updates (A3C: 20; 16 x 16 = 256 frames an update)
    steps_per_batch: int = key(16, POSITIVE)
    seed: int = key(0)
    # initial std of the Gaussian policy (steer, throttle, brake); a learned state-independent
    # log-std from there
    init_std: list[float] = key([0.3, 0.2, 0.2], each(above(0.0)))
    # floor of the policy's std, so the entropy bonus stays defined
    min_std: float = key(0.02, above(0.0))
    # hidden widths of each command's value head
    value_cells: list[int] = key([256], each(POSITIVE))
    # clip of the whole gradient's L2 norm before each Adam step
    max_grad_norm: float = key(1.0, above(0.0))
    # linear: the learning rate falls linearly to 0 over the run | none
    lr_decay: str = key("linear", one_of(("linear", "none")))
    # a NaN/Inf loss or gradient: stop naming the update | skip it
    nonfinite: str = key("stop", one_of(("stop", "skip")))
    loss: A2CLossSchema = group(A2CLossSchema)
    value_estimator: ValueEstimatorSchema = group(ValueEstimatorSchema)
    optimizer: OptimizerSchema = group(OptimizerSchema, lr=3.0e-4)
    # before the first update, then every this many frames and at the end
    eval: RLEvalSchema = group(RLEvalSchema, every_frames=30_000)


# -- modular pipeline (MP) ---------------------------------------------------------------
@dataclass
class SegmentationModelSchema:
    # widths at 1, 1/2, 1/4, 1/8 of the camera's resolution
    channels: list[int] = key([8, 16, 32, 64], Allowed(
        lambda v: len(v) >= 2 and all(POSITIVE.test(c) for c in v),
        "a list of at least two widths >= 1"))


@dataclass
class PerceptionSchema:
    """``conf/train_perception.yaml``."""

    frames: int = key(6000, POSITIVE)  # training frames: town1 under the four training weathers
    # keep every k-th step of each car (10 steps per simulated second)
    every_k: int = key(5, POSITIVE)
    # random routes with the task's traffic (vehicles, pedestrians)
    tasks: list[str] = key(["navigation_dynamic"], each_of(TASK_NAMES))
    # held-out frames per CoRL2017 condition (training, new_town, ...)
    eval_frames: int = key(400, POSITIVE)
    workers: int = key(2, POSITIVE)  # collection processes: one per core
    envs_per_worker: int = key(4, POSITIVE)  # towns stepped together in each process
    # CIL-style steering noise, so the car is also seen off its line
    perturbation: PerturbationSchema = group(PerturbationSchema, fraction=0.2)
    model: SegmentationModelSchema = group(SegmentationModelSchema)
    steps: int = key(1500, POSITIVE)  # optimiser steps
    batch_size: int = key(32, POSITIVE)
    lr: float = key(0.003, above(0.0))  # Adam; linear warm-up, then cosine decay to 1 %
    warmup_steps: int = key(100, POSITIVE)
    weight_decay: float = key(0.0, COUNT)
    # cross-entropy weight of a class: frequency ** -power (0: plain)
    class_weight_power: float = key(0.5, within(0.0, 2.0))
    # photometric augmentation, for weathers never seen
    augment: AugmentSchema = group(AugmentSchema)
    # eval/mean_iou (held-out training-condition frames), last.pt
    eval_every_steps: int = key(250, POSITIVE)
    log_every_steps: int = key(50, POSITIVE)  # train/loss, time/samples_per_s
    # stop | skip: a non-finite loss or gradient
    nonfinite: str = key("stop", one_of(("stop", "skip")))
    seed: int = key(0)


# -- benchmark ---------------------------------------------------------------------------
@dataclass
class VideosSchema:
    per_condition: int = key(2, COUNT)  # episodes recorded per condition (0: none), to videos/
    # one frame in this many steps (10 fps driving); a GIF frame lasts <= 655.35 s
    frame_every: int = key(5, within(1, MAX_FRAME_EVERY))


@dataclass
class EvaluateSchema:
    """``conf/evaluate.yaml``."""

    # autopilot | mp_oracle (MP's rules on true labels) | a shipped policy
    # (cirl_trl/benchmark/shipped/manifest.json: il, cirl) | a checkpoint: train_il's best.pt,
    # an RL actor.pt, train_perception's perception.pt (mp)
    policy: str = key("autopilot")
    # an actor's controls: cil, through the rules of CIL's released agent (models/control.py;
    # EXPERIMENTS E18) | raw: as the net outputs them; the RL baselines from scratch always raw
    # (untrained speed heads)
    control: str = key("cil", one_of(CONTROLS))
    # the number format MP's segmentation net predicts in: auto, bfloat16 where the CPU has
    # bfloat16 instructions (1.6x faster there, under 1 % of the pixels changed; EXPERIMENTS
    # E67), float32 elsewhere (bfloat16 emulated: 10x slower, E77) | bfloat16 | float32
    perception_precision: str = key("auto", one_of(("auto", *PRECISIONS)))
    # or the paper's extras: new_path, new_town_path2, new_weather2, new_town_weather2 (its
    # Table 3), weathers_town1, weathers_town2 (Table 4)
    conditions: list[str] = key(list(CONDITIONS), each_of(ALL_CONDITIONS))
    tasks: list[str] = key(list(TASK_NAMES), each_of(TASK_NAMES))
    poses: int = key(25, within(1, POSES_PER_TASK))  # pose pairs per task (CoRL2017: 25)
    # null: each condition's weathers; or a list that replaces them
    weathers: list[str] | None = key(None, optional(each_of(WEATHER_NAMES)))
    # null: all of them; N: the first N of each condition's set
    weathers_per_condition: int | None = key(None, optional(POSITIVE))
    nocrash: bool = key(False)  # true: any collision fails the episode (the NoCrash protocol)
    # true: every failure drives its whole time budget (CoRL2017's literal rule); false: it
    # ends once the goal is out of reach at full throttle (the same success rates, sooner)
    full_budget: bool = key(False)
    # processes driving episodes, each with its own copy of the policy
    workers: int = key(2, POSITIVE)
    envs_per_worker: int = key(25, POSITIVE)  # towns one process drives together
    # a worker's job, in batches of envs_per_worker episodes, through envs_per_worker towns
    # refilled as episodes end: the more, the shorter the tail where towns wait; a stopped
    # scoring goes on from its last finished job
    job_batches: int = key(6, POSITIVE)
    seed: int = key(0)  # episode i is seeded seed + i
    videos: VideosSchema = group(VideosSchema)


@dataclass
class FuzzSchema:
    """``conf/fuzz_env.yaml``."""

    steps: int = key(200_000, POSITIVE)  # env steps in all
    chunk_steps: int = key(5000, POSITIVE)  # steps per job; job i is seeded seed + i
    # an episode stops here, so that many settings are met
    max_episode_steps: int = key(600, POSITIVE)
    workers: int = key(2, POSITIVE)  # processes (one per core)
    seed: int = key(0)
    towns: list[str] = key(["town1", "town2"], each_of(TOWN_NAMES))
    tasks: list[str] = key(list(TASK_NAMES), each_of(TASK_NAMES))
    weathers: list[str] = key(list(WEATHER_NAMES), each_of(WEATHER_NAMES))


@dataclass
class DriveSchema:
    """``conf/drive.yaml`` (its ``env`` is checked as every town env is)."""

    # autopilot (privileged route follower) | random
    driver: str = key("autopilot", one_of(DRIVERS))
    seed: int = key(0)
    max_steps: int = key(2000, POSITIVE)  # policy steps, at 10 per simulated second
    frame_every: int = key(2, within(1, MAX_FRAME_EVERY))  # keep every n-th step in the video
    video: str = key("episode.gif")  # written in the run directory


@dataclass
class BenchEnvSchema:
    """``conf/bench_env.yaml``."""

    # the top-down camera's size for every figure but (c') and (h)
    camera: CameraSizeSchema = group(CameraSizeSchema)
    # (a) highway-env intersection-v0 is slow: fewer steps suffice
    stock_steps: int = key(600, POSITIVE)
    town_steps: int = key(5000, POSITIVE)  # (b) and (c)
    # (a), (c) and (c') in this many alternating rounds (their steps split over them), so
    # that each ratio to (a) compares figures measured moments apart
    rounds: int = key(3, POSITIVE)
    collector_frames: int = key(8000, POSITIVE)  # (d)
    num_envs: int = key(8, POSITIVE)  # towns per TownBatchEnv in (d)
    # (g), (h): frames each camera renders alone (timed: the render only)
    camera_frames: int = key(2000, POSITIVE)
    # (e), (f): towns of one scoring batch (evaluate.yaml's envs_per_worker)
    scoring_envs: int = key(25, POSITIVE)
    scoring_steps: int = key(200, POSITIVE)  # steps of them all
    seed: int = key(0)
    output: str = key("bench_env.json")  # written in the run directory


@dataclass
class BenchRLSchema:
    """``conf/bench_rl.yaml``."""

    # overrides of the RL stage (conf/train_rl.yaml) whose update is measured
    train_rl: list[str] = key([], OVERRIDES)
    updates: int = key(60, POSITIVE)  # timed updates of each, per round
    # the two take turns, round by round, so a busy moment hits both alike; the ratio printed is
    # the median of the rounds' ratios
    rounds: int = key(12, POSITIVE)
    # random transitions in each storage (the stage's layout)
    buffer_frames: int = key(20_000, POSITIVE)
    seed: int = key(0)
    output: str = key("bench_rl.json")  # written in the run directory


@dataclass
class RenderSheetsSchema:
    """``conf/render_sheets.yaml`` (its ``weather_view`` is checked as a town's config)."""

    out_dir: str = key("docs")
    seed: int = key(0)
    warmup_steps: int = key(20, COUNT)  # drive this many steps before taking the picture
    # the forward camera sheet's moments (steps into the same drive)
    forward_steps: list[int] = key([10, 30, 50], each(COUNT))


@dataclass
class DrawPosePairsSchema:
    """``conf/draw_pose_pairs.yaml``."""

    # the town whose pairs file (cirl_trl/envs/pose_pairs_data/<town>.json) is drawn (required)
    town: str | None = key(None, one_of(TOWN_NAMES))
    seed: int = key(0)  # CoRL2017's tasks: task k is drawn from seed + k
    path2_seed: int = key(100)  # the new-path Navigation routes
    # true: overwrite a town's existing file (its pairs are the benchmark: every result on
    # that town is then void)
    replace: bool = key(False)


@dataclass
class PlotRLCurvesSchema:
    """``conf/plot_rl_curves.yaml``."""

    # {label: a recipes/train_rl.py run directory, ...}
    runs: dict[str, str] | None = key(None, Allowed(
        lambda v: bool(v) and all(Path(p, "eval.json").is_file() for p in v.values()),
        "{label: run directory, ...} of finished RL runs (each with its eval.json)"))
    out: str = key("docs/rl_curves.png")
    title: str = key("TownBench training routes (success rate on fixed routes)")


# -- pipeline ----------------------------------------------------------------------------
TABLE1_METHODS = ("autopilot", "mp", "il", "rl_scratch", "rl_a3c", "cirl")
"""The rows of the paper's Table 1, in its order: the pipeline's methods."""
ABLATIONS = ("none", "steer_reward_off", "demo_replay", "more_steps", "reward_x10",
             "reward_div10", "no_speed_reward", "no_offroad_collision_reward", "paper_settings")
"""The paper's ablations (Tables 5 and 7), ``conf/ablation/<name>.yaml``; ``none``: CIRL;
``paper_settings``: the paper's RL settings where the defaults deviate from them."""


@dataclass
class PresetSchema:
    """``preset``: the pipeline's stage overrides (each stage checks its own config)."""

    name: str = key("default")
    note: str | None = key(None)  # printed at the top of the report
    # top_down | forward: every stage on that camera (forward: its whole 88 x 200 frame as the
    # crop, the actors' image_shape [3, 88, 200])
    camera: str = key("top_down", one_of(CAMERA_KINDS))
    # the rows of Table 1 this preset trains and scores, in the table's order; only their
    # stages run (cirl trains il's stage too, as its start)
    methods: list[str] = key(list(TABLE1_METHODS), Allowed(
        lambda v: isinstance(v, list) and bool(v) and len(set(v)) == len(v)
        and all(m in TABLE1_METHODS for m in v),
        f"a non-empty list of distinct methods from {', '.join(TABLE1_METHODS)}"))
    model: list[str] = key([], OVERRIDES)  # for train_il and train_rl: the network and its input
    collect_demos: list[str] = key([], OVERRIDES)
    train_il: list[str] = key([], OVERRIDES)
    train_rl: list[str] = key([], OVERRIDES)
    # the RL-from-scratch stage's own, after train_rl's: it keeps the actor learning rate 1e-6
    # it was measured at (E76: at CIRL's 3e-6, an A/B of the imitative stage only, E73, it
    # completes nothing)
    train_scratch: list[str] = key(["rl.actor_optimizer.lr=1.0e-6"], OVERRIDES)
    # the A2C row's budget: the recipe's default (120k frames)
    train_a2c: list[str] = key([], OVERRIDES)
    train_perception: list[str] = key([], OVERRIDES)
    evaluate: list[str] = key([], OVERRIDES)
    # evaluate overrides for CIRL on the paper's extra settings (Tables 3 and 4), or null
    extras: list[str] | None = key(None, optional(OVERRIDES))
    # CIRL's RL stage again with these rl.seed values, from the same imitation checkpoint; IL,
    # CIRL and each seed scored on the probe (report.md)
    rl_seeds: list[int] = key([1, 2], Allowed(
        lambda v: isinstance(v, list) and len(set(v)) == len(v)
        and all(isinstance(k, int) and k >= 0 for k in v),
        "a list of distinct integer seeds >= 0 ([] for none)"))
    # stages run at once (cirl_trl/pipeline.py: the order they start in, which run alone);
    # 1: one after another, each one's output on the console
    jobs: int = key(2, POSITIVE)


@dataclass
class AblationsSchema:
    """``conf/ablations.yaml``."""

    # conf/ablation/<name>.yaml: all but paper_settings
    names: list[str] = key(list(ABLATIONS[:-1]), each_of(ABLATIONS))
    # the imitation actor every run starts from (required)
    il_checkpoint: str | None = key(None, Allowed(
        bool, "the imitation checkpoint every ablation starts from (il_checkpoint=PATH)"))
    demos: str = key("data/demos")  # the demonstrations demo_replay loads
    # overrides for every run, e.g. a budget: [rl.total_frames=50000]
    train_rl: list[str] = key([], OVERRIDES)
    evaluate: list[str] = key(["tasks=[one_turn]", "videos.per_condition=0"], OVERRIDES)


SCHEMAS: dict[str, type] = {
    "town": TownSchema, "crop": CropSchema, "collect_demos": CollectDemosSchema,
    "il": ILSchema, "rl": RLSchema, "a2c": A2CSchema, "evaluate": EvaluateSchema,
    "fuzz_env": FuzzSchema, "train_perception": PerceptionSchema, "drive": DriveSchema,
    "bench_env": BenchEnvSchema, "bench_rl": BenchRLSchema, "render_sheets": RenderSheetsSchema,
    "plot_rl_curves": PlotRLCurvesSchema, "draw_pose_pairs": DrawPosePairsSchema,
    "preset": PresetSchema, "ablations": AblationsSchema,
}
for _name, _schema in SCHEMAS.items():
    ConfigStore.instance().store(group="cirl", name=_name, node=defaults(_schema))


def check_group(values: Mapping[str, Any] | DictConfig, name: str, prefix: str) -> None:
    """Check ``values`` against the schema ``cirl/<name>``; ``prefix`` names their place in
    the recipe's config (``"rl."``). Raises ConfigError on the first bad key."""
    check_values(values, SCHEMAS[name], prefix)


def _check_model(cfg: DictConfig) -> None:
    """The model builds, and takes the images the env's crop makes."""
    model = OmegaConf.to_container(cfg.model, resolve=True)
    if not str(model.get("_target_", "")).endswith("BranchedActorNet"):
        return
    crop = cfg.env.transforms.get("crop")
    if crop is not None:
        image = [3, crop.out_height or crop.height, crop.out_width or crop.width]
        if list(model["image_shape"]) != image:
            raise ConfigError(
                f"model.image_shape={list(model['image_shape'])}: the env's crop gives "
                f"images of {image}; set model.image_shape={image} or change env.transforms.crop")
    try:
        build_actor(model)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"model: {err}") from None


def _check_town(cfg: DictConfig) -> None:
    check_group(cfg.env.base_env.config, "town", "env.base_env.config.")
    camera = cfg.env.base_env.config.camera
    error = camera.kind == "forward" and forward_settings_error(camera.forward)
    if error:
        raise ConfigError(f"env.base_env.config.camera.{error}")
    crop = cfg.env.transforms.get("crop")
    if crop is None:
        return
    check_group(crop, "crop", "env.transforms.crop.")
    if camera.kind == "forward":
        camera = camera.forward
    if crop.top + crop.height > camera.height_px or crop.left + crop.width > camera.width_px:
        raise ConfigError(
            f"env.transforms.crop rows {crop.top}:{crop.top + crop.height}, columns "
            f"{crop.left}:{crop.left + crop.width} do not fit the camera's "
            f"{camera.height_px} x {camera.width_px} image")


def _check_lists(cfg: DictConfig) -> None:
    """The top-level training weathers and tasks of the RL recipe."""
    for name, valid in (("weathers", WEATHER_NAMES), ("tasks", TASK_NAMES)):
        value = cfg.get(name)
        if value is not None and not each_of(valid).test(list(value)):
            raise ConfigError(f"{name}={list(value)!r}: must be {each_of(valid).text}")


def _check_collector(cfg: DictConfig) -> None:
    backend = cfg.get("collector", {}).get("backend")
    if backend not in ("local", "ray"):
        raise ConfigError(f"collector.backend={backend!r}: must be one of local, ray "
                          "(collector=local or collector=ray)")


RECIPE_CHECKS = ("collect_demos", "train_il", "train_rl", "train_a2c", "evaluate", "fuzz_env",
                 "train_perception", "drive", "bench_env", "bench_rl", "render_sheets",
                 "plot_rl_curves", "pipeline", "ablations", "draw_pose_pairs")
"""Every recipe in ``recipes/``, each one's config checked by ``check_config``."""


DEVICE = Allowed(lambda v: isinstance(v, str) and (v in ("auto", "cpu", "cuda") or (
    v.startswith("cuda:") and v[5:].isdigit())), "auto, cpu, cuda or cuda:<index>")


def resolve_device(name: str) -> Any:
    """The torch device ``name`` means: ``auto`` is the GPU where there is one."""
    if not DEVICE.test(name):
        raise ConfigError(f"device={name!r}: must be {DEVICE.text}")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r}: no CUDA device is available here; use "
                          "device=auto or device=cpu")
    return torch.device(name)


def _check_collection_towns(cfg: DictConfig) -> None:
    # town k drives the k-th (task, weather) pair for the whole collection: pairs past the
    # number of towns would never be driven
    pairs, towns = len(cfg.tasks) * len(cfg.weathers), (cfg.collection.workers
                                                         * cfg.collection.envs_per_worker)
    if pairs > towns:
        raise ConfigError(f"collection.envs_per_worker={cfg.collection.envs_per_worker}: "
                          f"{len(cfg.tasks)} tasks x {len(cfg.weathers)} weathers need "
                          f"{pairs} towns, collection.workers={cfg.collection.workers} x "
                          f"envs_per_worker give {towns}; must be >= "
                          f"{-(-pairs // cfg.collection.workers)}")


def _check_action_dimensions(exploration: DictConfig) -> None:
    """The town's OU noise: a list gives one number per action (steer, throttle, brake)."""
    for name in ("mu", "sigma", "x0"):
        value = exploration[name]
        if isinstance(value, ListConfig) and len(value) != ACTION_DIM:
            raise ConfigError(f"rl.exploration.{name}={list(value)!r}: must be a number or "
                              f"{ACTION_DIM} numbers (steer, throttle, brake)")


def check_config(cfg: DictConfig, recipe: str) -> None:
    """Check the composed config of ``recipe`` (``train_rl``, ``evaluate``, ...) before
    anything is built; raises ConfigError naming the key, its value and what is allowed."""
    town = is_town(cfg.get("env"))
    if recipe in ("collect_demos", "evaluate", "fuzz_env", "train_perception", "drive",
                  "bench_env", "bench_rl", "render_sheets", "plot_rl_curves", "ablations",
                  "draw_pose_pairs"):
        check_group(cfg, recipe, "")
        if recipe == "collect_demos":
            _check_collection_towns(cfg)
        if recipe == "render_sheets":  # a town's config, TownEnv's defaults for the rest
            check_group(OmegaConf.merge(TownEnv.default_config(), cfg.weather_view), "town",
                        "weather_view.")
    elif recipe == "pipeline":
        check_group(cfg.preset, "preset", "preset.")
        if cfg.preset.rl_seeds and "cirl" not in cfg.preset.methods:
            raise ConfigError(f"preset.rl_seeds={list(cfg.preset.rl_seeds)}: CIRL's RL stage "
                              f"over seeds needs cirl in preset.methods "
                              f"({list(cfg.preset.methods)}), or preset.rl_seeds=[]")
    elif recipe == "train_il":
        check_group(cfg.il, "il", "il.")
    elif recipe == "train_rl":
        check_group(cfg.rl, "rl", "rl.")
        _check_collector(cfg)
        if cfg.init not in ("il", "scratch"):
            raise ConfigError(f"init={cfg.init!r}: must be one of il, scratch")
        if cfg.init == "il" and not cfg.il_checkpoint:
            raise ConfigError(f"il_checkpoint={cfg.il_checkpoint!r}: init=il needs an imitation "
                              "checkpoint (il_checkpoint=PATH, e.g. runs/train_il/<run>/"
                              "checkpoints/best.pt); init=scratch needs none")
        if town:
            _check_lists(cfg)
            _check_action_dimensions(cfg.rl.exploration)
    elif recipe == "train_a2c":
        check_group(cfg.a2c, "a2c", "a2c.")
        _check_collector(cfg)
        if town:
            _check_lists(cfg)
    else:
        raise ValueError(f"unknown recipe {recipe!r}; checked: {', '.join(RECIPE_CHECKS)}")
    if town:
        _check_town(cfg)
    if "model" in cfg:
        _check_model(cfg)
    if "device" in cfg:
        resolve_device(cfg.device)
    if "num_threads" in cfg and not POSITIVE.test(cfg.num_threads):
        raise ConfigError(f"num_threads={cfg.num_threads!r}: must be {POSITIVE.text}")


def recipe(name: str) -> Callable[[Callable[[DictConfig], Any]], Callable[[DictConfig], Any]]:
    """Decorates a recipe's main (under ``@hydra.main``): its config is checked first, and a
    user's mistake (a bad value, a damaged or foreign file, a run gone non-finite) exits
    with one line naming it instead of a traceback; anything else propagates as a bug."""
    def decorate(main: Callable[[DictConfig], Any]) -> Callable[[DictConfig], Any]:
        @functools.wraps(main)  # hydra unwraps it to find the recipe's file
        def run(cfg: DictConfig) -> Any:
            try:
                check_config(cfg, name)
                return main(cfg)
            except RECIPE_ERRORS as err:
                sys.exit(f"{name}: {err}")

        return run

    return decorate
