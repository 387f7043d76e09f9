"""What ``policy=...`` names: the autopilot, the rules on true labels, a shipped policy
(``benchmark/shipped.py``) or a checkpoint.

A checkpoint says what it holds: an actor (imitation ``il``, or an RL stage's ``cirl``,
``rl_scratch``, ``rl_a3c``) or a perception net (the modular pipeline, ``mp``).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Transform

from cirl_trl.benchmark.shipped import shipped_checkpoint, shipped_manifest
from cirl_trl.envs.town_env import camera_view
from cirl_trl.errors import CheckpointError
from cirl_trl.evaluation.episodes import autopilot_policy
from cirl_trl.models import make_actor, method_control, with_control
from cirl_trl.models.checkpoint import load_actor, preprocess_transforms
from cirl_trl.models.precision import cpu_has_bfloat16, resolve_precision
from cirl_trl.modular.policy import ModularPolicy
from cirl_trl.modular.segmentation import PERCEPTION_KIND, load_perception

logger = logging.getLogger(__name__)

NAMED_POLICIES = ("autopilot", "mp_oracle")
"""Policies named by a word; so are the shipped ones; any other ``policy=`` value is a
checkpoint file."""


@dataclass
class LoadedPolicy:
    """A policy ready for the suite, with what its episodes need."""

    module: TensorDictModuleBase
    method: str
    """The row it scores as in results.json."""
    transforms: list[Transform] = field(default_factory=list)
    """The image preprocessing it was trained with."""
    expert: bool = False
    """The episodes run ``ExpertTownEnv`` (the autopilot acts with its expert action)."""
    env_config: dict[str, Any] = field(default_factory=dict)
    """Env config entries it needs (``labels`` for the rules on true labels)."""


def _kind(path: Path) -> str | None:
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # read_checkpoint reports a damaged file properly
        return None
    return payload.get("kind") if isinstance(payload, dict) else None


def policy_source(spec: str | Path) -> str | Path:
    """What ``policy=spec`` names: a word of ``NAMED_POLICIES``, or a checkpoint file (for
    a shipped policy's name, its file, checked against the manifest's SHA-256)."""
    if isinstance(spec, Path) or spec in NAMED_POLICIES:
        return spec
    if spec in shipped_manifest():
        try:
            return shipped_checkpoint(spec)
        except CheckpointError as err:
            raise CheckpointError(f"policy={spec}: {err}") from None
    return Path(spec)


def _check_camera(spec: str | Path, payload: Mapping[str, Any], camera: Mapping[str, Any]
                  ) -> None:
    """A policy is scored on the camera it learnt from: another camera's images would still
    fit its crop (a top-down crop lies inside a forward frame) and score nonsense. A
    checkpoint that records no camera predates the forward camera: it learnt top-down."""
    scored = camera_view(camera)
    learnt = payload.get("camera")
    if learnt is None:
        learnt, scored = {"kind": "top_down"}, {"kind": scored["kind"]}
    if dict(learnt) != scored:
        raise CheckpointError(
            f"policy={spec} learnt from the camera {_settings(learnt)}, the env has "
            f"{_settings(scored)}; set env.base_env.config.camera as it was trained")


def _settings(view: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in view.items())


def load_policy(spec: str | Path, env_config: Mapping[str, Any],
                fallback_transforms: list[Transform] | None = None,
                control: str = "cil", perception_precision: str = "float32"
                ) -> LoadedPolicy:
    """The policy ``spec`` names (see ``policy_source``), for towns of ``env_config`` (its
    camera).

    ``control``: how an actor's controls reach the car (``models/control.py``: ``cil``,
    through the rules of CIL's agent; ``raw``, as the net outputs them); the autopilot and
    MP have their own; ``perception_precision``: the number format MP's net predicts in
    (``auto`` or a key of ``models.precision.PRECISIONS``; ``resolve_precision``).

    ``fallback_transforms``: for an actor checkpoint written before checkpoints recorded
    their preprocessing. Raises CheckpointError naming the file and what is valid.
    """
    camera = env_config["camera"]
    source = policy_source(spec)
    if source == "autopilot":
        return LoadedPolicy(autopilot_policy(), "autopilot", expert=True)
    if source == "mp_oracle":
        return LoadedPolicy(ModularPolicy(camera), "mp_oracle", env_config={"labels": True})
    path = Path(source)
    valid = (f"valid: {', '.join((*NAMED_POLICIES, *sorted(shipped_manifest())))}, an "
             "imitation checkpoint (train_il's best.pt), an RL actor.pt (train_rl, "
             "train_a2c) or a perception.pt (train_perception)")
    if not path.is_file():
        raise CheckpointError(f"policy={spec}: {path} does not exist; {valid}")
    try:
        if _kind(path) == PERCEPTION_KIND:
            net, payload = load_perception(path)
            _check_camera(spec, payload, camera)
            precision = resolve_precision(perception_precision)
            if perception_precision == "auto":
                logger.info("perception_precision=auto: MP's net predicts in %s on this CPU",
                            precision)
            elif precision == "bfloat16" and not cpu_has_bfloat16():
                logger.warning(
                    "perception_precision=bfloat16: this CPU has no bfloat16 instructions "
                    "(AVX512-BF16, AMX), where MP's net predicts about 10x slower than in "
                    "float32 (EXPERIMENTS E77); perception_precision=float32 is faster here")
            return LoadedPolicy(ModularPolicy(camera, net, precision=precision),
                                "mp")
        net, payload = load_actor(path)
    except CheckpointError as err:
        raise CheckpointError(f"policy={spec}: {err}; {valid}") from None
    _check_camera(spec, payload, camera)
    transforms = preprocess_transforms(payload)
    # imitation checkpoints are "il"; the RL stages' actor.pt say which row they are
    method = payload.get("method", "il")
    return LoadedPolicy(with_control(make_actor(net), method_control(method, control)), method,
                        transforms if transforms is not None else list(fallback_transforms or []))
