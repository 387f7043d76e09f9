"""Schemas of the project's config groups, checked when a recipe starts.

Each schema is a dataclass registered in Hydra's ConfigStore as ``schema/<name>``. Its
fields are the keys this project owns (torchrl's own config nodes keep their own
schemas), typed for OmegaConf, each with the values it allows. ``check_config`` checks a
recipe's composed config against them before anything is built, so a mistyped override
fails in a second with the key, the value and what is allowed; ``recipe`` turns such
plain user mistakes (``errors.RECIPE_ERRORS``) into a one-line exit instead of a traceback.

The allowed values come from the modules that define them (the envs' names, the models'
controls, the videos' frame limit), so this module sits just above those, and the stages
that check their own groups (the RL stages, perception) import it.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from cirl_trl.envs.camera import MAX_CAMERA_PX, MIN_CAMERA_PX
from cirl_trl.envs.conditions import ALL_CONDITIONS
from cirl_trl.envs.forward_camera import FORWARD_RANGES, forward_settings_error
from cirl_trl.envs.pose_pairs import POSES_PER_TASK
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.torchrl_env import is_town
from cirl_trl.envs.town_env import CAMERA_KINDS, TownEnv
from cirl_trl.envs.towns import TOWN_NAMES
from cirl_trl.envs.weathers import WEATHER_IDS
from cirl_trl.errors import RECIPE_ERRORS, ConfigError
from cirl_trl.evaluation.videos import MAX_FRAME_EVERY
from cirl_trl.expert.drive import DRIVERS
from cirl_trl.models import CONTROLS, build_actor
from cirl_trl.models.branched import ACTION_DIM


@dataclass(frozen=True)
class Allowed:
    """What a key accepts: a test and the words that describe it."""

    test: Callable[[Any], bool]
    text: str


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def at_least(low: float) -> Allowed:
    return Allowed(lambda v: _number(v) and v >= low, f">= {low}")


def above(low: float) -> Allowed:
    return Allowed(lambda v: _number(v) and v > low, f"> {low}")


def within(low: float, high: float, high_open: bool = False) -> Allowed:
    """``[low, high]``, or ``[low, high)`` with ``high_open``."""
    return Allowed(lambda v: _number(v) and low <= v and (v < high if high_open else v <= high),
                   f"in [{low}, {high}{')' if high_open else ']'}")


def one_of(names: Collection[str]) -> Allowed:
    return Allowed(lambda v: v in names, f"one of {', '.join(names)}")


def each_of(names: Collection[str]) -> Allowed:
    """A non-empty list of ``names``."""
    return Allowed(lambda v: len(v) > 0 and all(n in names for n in v),
                   f"a non-empty list of {', '.join(names)}")


def each(allowed: Allowed) -> Allowed:
    """A non-empty list whose every item is ``allowed``."""
    return Allowed(lambda v: len(v) > 0 and all(allowed.test(x) for x in v),
                   f"a non-empty list of numbers {allowed.text}")


def span(allowed: Allowed) -> Allowed:
    """A ``[min, max]`` pair of numbers ``allowed``, min <= max."""
    return Allowed(lambda v: len(v) == 2 and all(allowed.test(x) for x in v) and v[0] <= v[1],
                   f"a [min, max] pair of numbers {allowed.text} with min <= max")


def optional(allowed: Allowed) -> Allowed:
    return Allowed(lambda v: v is None or allowed.test(v), f"null or {allowed.text}")


def per_dimension(allowed: Allowed) -> Allowed:
    """One number ``allowed`` for every action dimension, or a list of them, one each."""
    return Allowed(lambda v: allowed.test(v) or (isinstance(v, list) and each(allowed).test(v)),
                   f"a number or a list of numbers (one per action dimension), each "
                   f"{allowed.text}")


def _parses(overrides: list) -> bool:
    try:
        OverridesParser.create().parse_overrides([str(o) for o in overrides])
    except HydraException:
        return False
    return True


OVERRIDES = Allowed(lambda v: isinstance(v, list) and _parses(v),
                    "a list of Hydra overrides (key=value)")
"""A stage's overrides, parsed as Hydra will parse them when the stage starts: a malformed
one fails now, not hours into a pipeline (a key its recipe lacks fails at its stage)."""


def key(allowed: Allowed | None = None) -> Any:
    """A schema field with no default (the YAML gives it) and the values it allows."""
    return field(default=MISSING, metadata={"allowed": allowed})


def group(schema: type) -> Any:
    return field(default_factory=schema)


POSITIVE = at_least(1)
FINITE = Allowed(_number, "finite")
COUNT = at_least(0)
PROBABILITY = within(0.0, 1.0, high_open=True)
POSE = within(0, POSES_PER_TASK - 1)
WEATHER_NAMES = tuple(WEATHER_IDS)


# -- env ---------------------------------------------------------------------------------
@dataclass
class CameraSizeSchema:
    height_px: int = key(at_least(8))
    width_px: int = key(at_least(8))


def _open(low: float, high: float) -> Allowed:
    return Allowed(lambda v: _number(v) and low < v < high, f"in ({low:g}, {high:g})")


CAMERA_PX = within(MIN_CAMERA_PX, MAX_CAMERA_PX)


@dataclass
class ForwardCameraSchema:
    """``camera.forward``: the pinhole camera (``forward_camera.ForwardCamera``); that its
    pitch shows the ground at its resolution and field of view is checked after these."""

    height_px: int = key(CAMERA_PX)
    width_px: int = key(CAMERA_PX)
    mount_height_m: float = key(_open(*FORWARD_RANGES["mount_height_m"]))
    pitch_down_deg: float = key(_open(*FORWARD_RANGES["pitch_down_deg"]))
    fov_deg: float = key(_open(*FORWARD_RANGES["fov_deg"]))
    max_range_m: float = key(_open(*FORWARD_RANGES["max_range_m"]))


@dataclass
class CameraSchema(CameraSizeSchema):
    kind: str = key(one_of(CAMERA_KINDS))
    m_per_px: float = key(within(0.05, 2.0))
    ego_row_fraction: float = key(Allowed(lambda v: _number(v) and 0 < v < 1, "in (0, 1)"))
    forward: ForwardCameraSchema = group(ForwardCameraSchema)


@dataclass
class TownSchema:
    """``env.base_env.config``: the town env's settings."""

    town: str = key(one_of(TOWN_NAMES))
    weather: str = key(one_of(WEATHER_NAMES))
    task: str = key(one_of(TASK_NAMES))
    pose_index: int | None = key(optional(POSE))
    terminate_on_collision: bool = key()
    vehicles: int | None = key(optional(COUNT))
    pedestrians: int | None = key(optional(COUNT))
    labels: bool = key()
    camera: CameraSchema = group(CameraSchema)


@dataclass
class CropSchema:
    """``env.transforms.crop``: CropResize's rows, columns and output size."""

    top: int = key(COUNT)
    left: int = key(COUNT)
    height: int = key(POSITIVE)
    width: int = key(POSITIVE)
    out_height: int | None = key(optional(POSITIVE))
    out_width: int | None = key(optional(POSITIVE))


# -- data --------------------------------------------------------------------------------
@dataclass
class DataSchema:
    path: str = key()
    frames: int | None = key(optional(POSITIVE))
    hours: float | None = key(optional(above(0.0)))


@dataclass
class CollectionSchema:
    workers: int = key(POSITIVE)
    envs_per_worker: int = key(POSITIVE)
    steps_per_batch: int = key(POSITIVE)
    seed: int = key()


@dataclass
class PerturbationSchema:
    fraction: float = key(PROBABILITY)
    duration_s: list[float] = key(span(above(0.0)))
    peak_steer: list[float] = key(span(within(0.0, 1.0)))


@dataclass
class StopsSchema:
    every_s: float = key(COUNT)
    hold_s: list[float] = key(span(above(0.0)))
    min_speed_kmh: float = key(COUNT)


@dataclass
class CollectDemosSchema:
    """``conf/collect_demos.yaml``."""

    data: DataSchema = group(DataSchema)
    collection: CollectionSchema = group(CollectionSchema)
    town: str = key(one_of(TOWN_NAMES))
    weathers: list[str] = key(each_of(WEATHER_NAMES))
    tasks: list[str] = key(each_of(TASK_NAMES))
    perturbation: PerturbationSchema = group(PerturbationSchema)
    stops: StopsSchema = group(StopsSchema)


# -- imitation ---------------------------------------------------------------------------
@dataclass
class LossWeightsSchema:
    steer: float = key(COUNT)
    throttle: float = key(COUNT)
    brake: float = key(COUNT)
    speed: float = key(COUNT)


@dataclass
class AugmentSchema:
    enabled: bool = key()
    probability: float = key(within(0.0, 1.0))
    brightness: float = key(within(0.0, 1.0))
    contrast: float = key(within(0.0, 1.0))
    colour: float = key(within(0.0, 1.0))
    noise_std: float = key(within(0.0, 1.0))


@dataclass
class ILSchema:
    """``il``: the imitation stage."""

    steps: int = key(POSITIVE)
    batch_size: int = key(POSITIVE)
    sampling: str = key(one_of(("uniform", "command")))
    brake_share: float | None = key(optional(PROBABILITY))
    lr: float = key(above(0.0))
    weight_decay: float = key(COUNT)
    lr_decay_steps: int = key(POSITIVE)
    lr_decay_factor: float = key(Allowed(lambda v: _number(v) and 0 < v <= 1, "in (0, 1]"))
    loss_weights: LossWeightsSchema = group(LossWeightsSchema)
    exclude_perturbed: bool = key()
    validation_fraction: float = key(PROBABILITY)
    split_seed: int = key()
    max_validation_frames: int = key(POSITIVE)
    eval_every_steps: int = key(POSITIVE)
    log_every_steps: int = key(POSITIVE)
    seed: int = key()
    nonfinite: str = key(one_of(("stop", "skip")))
    augment: AugmentSchema = group(AugmentSchema)


# -- reinforcement -----------------------------------------------------------------------
@dataclass
class LossSchema:
    gamma: float = key(PROBABILITY)


@dataclass
class TargetUpdaterSchema:
    tau: float = key(Allowed(lambda v: _number(v) and 0 < v <= 1, "in (0, 1]"))


@dataclass
class OptimizerSchema:
    lr: float = key(above(0.0))


@dataclass
class StorageSchema:
    max_size: int = key(POSITIVE)


@dataclass
class ReplayBufferSchema:
    batch_size: int = key(POSITIVE)
    storage: StorageSchema = group(StorageSchema)


@dataclass
class DemoReplaySchema:
    enabled: bool = key()
    data_path: str = key()
    priority_eps: float = key(above(0.0))
    demo_bonus: float = key(COUNT)


@dataclass
class RLEvalSchema:
    every_frames: int = key(POSITIVE)
    poses: list[int] = key(each(POSE))
    tasks: list[str] = key(each_of(TASK_NAMES))
    weather: str = key(one_of(WEATHER_NAMES))
    episodes: int = key(POSITIVE)
    video: bool = key()
    video_frame_every: int = key(POSITIVE)


@dataclass
class ExplorationSchema:
    """``rl.exploration``: the OU noise (``reinforcement.exploration.ou_exploration``)."""

    mu: Any = key(per_dimension(FINITE))
    sigma: Any = key(per_dimension(at_least(0)))
    theta: float = key(Allowed(lambda v: _number(v) and 0 < v <= 1, "in (0, 1]"))
    x0: Any = key(per_dimension(FINITE))


@dataclass
class RLSchema:
    """``rl``: the imitative DDPG stage (torchrl's nodes checked for the keys used here)."""

    total_frames: int = key(POSITIVE)
    frames_factor: float = key(Allowed(lambda v: _number(v) and 0 < v <= 100, "in (0, 100]"))
    warmup_frames: int = key(COUNT)
    critic_warmup_frames: int = key(COUNT)
    anchor_weight: float = key(COUNT)
    anchor_action_weights: list[float] = key(Allowed(
        lambda v: len(v) == 3 and all(_number(x) and x >= 0 for x in v),
        "3 numbers >= 0 (steer, throttle, brake)"))
    updates_per_frame: float = key(Allowed(lambda v: _number(v) and 0 < v <= 64, "in (0, 64]"))
    encoder: str = key(one_of(("frozen", "finetune")))
    control: str = key(one_of(CONTROLS))
    critic_cells: list[int] = key(each(POSITIVE))
    workers: int = key(POSITIVE)
    envs_per_worker: int = key(POSITIVE)
    steps_per_batch: int = key(POSITIVE)
    seed: int = key()
    nonfinite: str = key(one_of(("stop", "skip")))
    checkpoint_replay: bool = key()
    loss: LossSchema = group(LossSchema)
    target_net_updater: TargetUpdaterSchema = group(TargetUpdaterSchema)
    actor_optimizer: OptimizerSchema = group(OptimizerSchema)
    critic_optimizer: OptimizerSchema = group(OptimizerSchema)
    lr_decay: str = key(one_of(("linear", "none")))
    replay_buffer: ReplayBufferSchema = group(ReplayBufferSchema)
    demo_replay: DemoReplaySchema = group(DemoReplaySchema)
    eval: RLEvalSchema = group(RLEvalSchema)
    exploration: ExplorationSchema = group(ExplorationSchema)


@dataclass
class ValueEstimatorSchema:
    gamma: float = key(PROBABILITY)
    lmbda: float = key(within(0.0, 1.0))


@dataclass
class A2CLossSchema:
    entropy_coeff: float = key(COUNT)
    critic_coeff: float = key(above(0.0))


@dataclass
class A2CSchema:
    """``a2c``: the A2C ("RL (A3C)") baseline (torchrl's nodes checked for the keys used)."""

    total_frames: int = key(POSITIVE)
    workers: int = key(POSITIVE)
    envs_per_worker: int = key(POSITIVE)
    steps_per_batch: int = key(POSITIVE)
    seed: int = key()
    init_std: list[float] = key(each(above(0.0)))
    min_std: float = key(above(0.0))
    value_cells: list[int] = key(each(POSITIVE))
    max_grad_norm: float = key(above(0.0))
    lr_decay: str = key(one_of(("linear", "none")))
    nonfinite: str = key(one_of(("stop", "skip")))
    loss: A2CLossSchema = group(A2CLossSchema)
    value_estimator: ValueEstimatorSchema = group(ValueEstimatorSchema)
    optimizer: OptimizerSchema = group(OptimizerSchema)
    eval: RLEvalSchema = group(RLEvalSchema)


# -- modular pipeline (MP) -------------------------------------------------------------
@dataclass
class SegmentationModelSchema:
    channels: list[int] = key(Allowed(lambda v: len(v) >= 2 and all(POSITIVE.test(c) for c in v),
                                      "a list of at least two widths >= 1"))


@dataclass
class PerceptionSchema:
    """``conf/train_perception.yaml``."""

    frames: int = key(POSITIVE)
    every_k: int = key(POSITIVE)
    tasks: list[str] = key(each_of(TASK_NAMES))
    eval_frames: int = key(POSITIVE)
    workers: int = key(POSITIVE)
    envs_per_worker: int = key(POSITIVE)
    perturbation: PerturbationSchema = group(PerturbationSchema)
    model: SegmentationModelSchema = group(SegmentationModelSchema)
    steps: int = key(POSITIVE)
    batch_size: int = key(POSITIVE)
    lr: float = key(above(0.0))
    warmup_steps: int = key(POSITIVE)
    weight_decay: float = key(COUNT)
    class_weight_power: float = key(within(0.0, 2.0))
    augment: AugmentSchema = group(AugmentSchema)
    eval_every_steps: int = key(POSITIVE)
    log_every_steps: int = key(POSITIVE)
    nonfinite: str = key(one_of(("stop", "skip")))
    seed: int = key()


# -- benchmark ---------------------------------------------------------------------------
@dataclass
class VideosSchema:
    per_condition: int = key(COUNT)
    frame_every: int = key(within(1, MAX_FRAME_EVERY))  # a GIF frame lasts <= 655.35 s


@dataclass
class EvaluateSchema:
    """``conf/evaluate.yaml``."""

    policy: str = key()
    control: str = key(one_of(CONTROLS))
    conditions: list[str] = key(each_of(ALL_CONDITIONS))
    tasks: list[str] = key(each_of(TASK_NAMES))
    poses: int = key(within(1, POSES_PER_TASK))
    weathers: list[str] | None = key(optional(each_of(WEATHER_NAMES)))
    weathers_per_condition: int | None = key(optional(POSITIVE))
    nocrash: bool = key()
    workers: int = key(POSITIVE)
    envs_per_worker: int = key(POSITIVE)
    seed: int = key()
    videos: VideosSchema = group(VideosSchema)


@dataclass
class FuzzSchema:
    """``conf/fuzz_env.yaml``."""

    steps: int = key(POSITIVE)
    chunk_steps: int = key(POSITIVE)
    max_episode_steps: int = key(POSITIVE)
    workers: int = key(POSITIVE)
    seed: int = key()
    towns: list[str] = key(each_of(TOWN_NAMES))
    tasks: list[str] = key(each_of(TASK_NAMES))
    weathers: list[str] = key(each_of(WEATHER_NAMES))


@dataclass
class DriveSchema:
    """``conf/drive.yaml`` (its ``env`` is checked as every town env is)."""

    driver: str = key(one_of(DRIVERS))
    seed: int = key()
    max_steps: int = key(POSITIVE)
    frame_every: int = key(within(1, MAX_FRAME_EVERY))
    video: str = key()


@dataclass
class BenchEnvSchema:
    """``conf/bench_env.yaml``."""

    camera: CameraSizeSchema = group(CameraSizeSchema)
    stock_steps: int = key(POSITIVE)
    town_steps: int = key(POSITIVE)
    collector_frames: int = key(POSITIVE)
    num_envs: int = key(POSITIVE)
    camera_frames: int = key(POSITIVE)
    scoring_envs: int = key(POSITIVE)
    scoring_steps: int = key(POSITIVE)
    seed: int = key()
    output: str = key()


@dataclass
class BenchRLSchema:
    """``conf/bench_rl.yaml``."""

    train_rl: list[str] = key(OVERRIDES)
    updates: int = key(POSITIVE)
    rounds: int = key(POSITIVE)
    buffer_frames: int = key(POSITIVE)
    seed: int = key()
    output: str = key()


@dataclass
class RenderSheetsSchema:
    """``conf/render_sheets.yaml`` (its ``weather_view`` is checked as a town's config)."""

    out_dir: str = key()
    seed: int = key()
    warmup_steps: int = key(COUNT)
    forward_steps: list[int] = key(each(COUNT))


@dataclass
class PlotRLCurvesSchema:
    """``conf/plot_rl_curves.yaml``."""

    runs: dict[str, str] | None = key(Allowed(
        lambda v: bool(v) and all(Path(p, "eval.json").is_file() for p in v.values()),
        "{label: run directory, ...} of finished RL runs (each with its eval.json)"))
    out: str = key()
    title: str = key()


# -- pipeline ----------------------------------------------------------------------------
ABLATIONS = ("none", "steer_reward_off", "demo_replay", "more_steps", "reward_x10",
             "reward_div10", "no_speed_reward", "no_offroad_collision_reward", "paper_settings")
"""The paper's ablations (Tables 5 and 7), ``conf/ablation/<name>.yaml``; ``none``: CIRL;
``paper_settings``: the paper's RL settings where the defaults deviate from them."""


@dataclass
class PresetSchema:
    """``preset``: the pipeline's stage overrides (each stage checks its own config)."""

    name: str = key()
    note: str | None = key()
    camera: str = key(one_of(CAMERA_KINDS))
    model: list[str] = key(OVERRIDES)
    collect_demos: list[str] = key(OVERRIDES)
    train_il: list[str] = key(OVERRIDES)
    train_rl: list[str] = key(OVERRIDES)
    train_a2c: list[str] = key(OVERRIDES)
    train_perception: list[str] = key(OVERRIDES)
    evaluate: list[str] = key(OVERRIDES)
    extras: list[str] | None = key(optional(OVERRIDES))
    rl_seeds: list[int] = key(Allowed(
        lambda v: isinstance(v, list) and len(set(v)) == len(v)
        and all(isinstance(k, int) and k >= 0 for k in v),
        "a list of distinct integer seeds >= 0 ([] for none)"))


@dataclass
class AblationsSchema:
    """``conf/ablations.yaml``."""

    names: list[str] = key(each_of(ABLATIONS))
    il_checkpoint: str | None = key(Allowed(
        bool, "the imitation checkpoint every ablation starts from (il_checkpoint=PATH)"))
    demos: str = key()
    train_rl: list[str] = key(OVERRIDES)
    evaluate: list[str] = key(OVERRIDES)


SCHEMAS: dict[str, type] = {
    "town": TownSchema, "crop": CropSchema, "collect_demos": CollectDemosSchema,
    "il": ILSchema, "rl": RLSchema, "a2c": A2CSchema, "evaluate": EvaluateSchema,
    "fuzz_env": FuzzSchema, "train_perception": PerceptionSchema, "drive": DriveSchema,
    "bench_env": BenchEnvSchema, "bench_rl": BenchRLSchema, "render_sheets": RenderSheetsSchema,
    "plot_rl_curves": PlotRLCurvesSchema, "preset": PresetSchema, "ablations": AblationsSchema,
}
for _name, _schema in SCHEMAS.items():
    ConfigStore.instance().store(group="schema", name=_name, node=_schema)


def _pick(values: Mapping[str, Any], schema: type) -> dict[str, Any]:
    """The keys of ``values`` that ``schema`` knows, nested schemas picked alike."""
    picked = {}
    for f in fields(schema):
        if f.name not in values:
            continue
        value = values[f.name]
        nested = f.default_factory if f.default_factory is not MISSING else None
        if is_dataclass(nested) and isinstance(value, Mapping):
            value = _pick(value, nested)
        picked[f.name] = value
    return picked


def _check_ranges(node: DictConfig, schema: type, prefix: str) -> None:
    for f in fields(schema):
        value = node[f.name]
        nested = f.default_factory if f.default_factory is not MISSING else None
        if is_dataclass(nested):
            _check_ranges(value, nested, f"{prefix}{f.name}.")
            continue
        allowed = f.metadata.get("allowed")
        if isinstance(value, (ListConfig, DictConfig)):
            value = OmegaConf.to_container(value)
        if allowed is not None and not allowed.test(value):
            raise ConfigError(f"{prefix}{f.name}={value!r}: must be {allowed.text}")


def check_group(values: Mapping[str, Any] | DictConfig, name: str, prefix: str) -> None:
    """Check ``values`` against the schema ``schema/<name>``; ``prefix`` names their place
    in the recipe's config (``"rl."``). Raises ConfigError on the first bad key."""
    if isinstance(values, DictConfig):
        values = OmegaConf.to_container(values, resolve=True)
    schema = SCHEMAS[name]
    try:
        typed = OmegaConf.merge(OmegaConf.structured(schema), _pick(values, schema))
        missing = sorted(OmegaConf.missing_keys(typed))
        if missing:
            raise ConfigError(f"{prefix}{missing[0]} is missing")
    except OmegaConfBaseException as err:
        value = getattr(err, "value", None)
        reason = str(err.msg).splitlines()[0] if getattr(err, "msg", None) else str(err)
        raise ConfigError(f"{prefix}{err.full_key}={value!r}: {reason}") from None
    _check_ranges(typed, schema, prefix)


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
                 "plot_rl_curves", "pipeline", "ablations")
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
                  "bench_env", "bench_rl", "render_sheets", "plot_rl_curves", "ablations"):
        check_group(cfg, recipe, "")
        if recipe == "collect_demos":
            _check_collection_towns(cfg)
        if recipe == "render_sheets":  # a town's config, TownEnv's defaults for the rest
            check_group(OmegaConf.merge(TownEnv.default_config(), cfg.weather_view), "town",
                        "weather_view.")
    elif recipe == "pipeline":
        check_group(cfg.preset, "preset", "preset.")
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
