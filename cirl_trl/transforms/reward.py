"""CIRL's reward module (Liang et al., ECCV 2018, Section 3.2).

The reward is a sum of five terms computed from the simulator measurements after the
action is taken, conditioned on the command under which the action was taken:

    r = r_s(c) + r_v(c) + r_r + r_o + r_d

- ``steer`` r_s: abnormal steer angle, -15 when the steer is opposite to the command
  for TurnLeft / TurnRight (beyond ``turn_steer_dead_band``, 0 in the paper), -20 when
  |steer| > 0.2 for Straight, 0 otherwise.
- ``speed`` r_v (km/h): min(25, v) for Follow, min(35, v) for Straight, and for the turns
  v up to 20 km/h, then 40 - v.
- ``offroad`` r_r: -100 on overlap with the sidewalk (off-road).
- ``opposite_lane`` r_o: -100 on overlap with the opposite lane.
- ``collision`` r_d: -100 for a collision with a vehicle or a pedestrian, -50 for any
  other collision (trees, poles, ...).

Steering follows CARLA's sign: positive steer turns right.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch
from tensordict import TensorDictBase, unravel_key
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from cirl_trl.envs.commands import Command

STEER_OPPOSITE_TURN_REWARD = -15.0
"""r_s when the steer points away from the turn of a TurnLeft / TurnRight command."""
STEER_STRAIGHT_REWARD = -20.0
"""r_s when |steer| exceeds ``STRAIGHT_STEER_LIMIT`` under Straight."""
STRAIGHT_STEER_LIMIT = 0.2
"""Largest |steer| (normalised, in [-1, 1]) that Straight tolerates without penalty."""
FOLLOW_SPEED_CAP_KMH = 25.0
"""r_v = min(25, v) under Follow."""
STRAIGHT_SPEED_CAP_KMH = 35.0
"""r_v = min(35, v) under Straight."""
TURN_SPEED_PEAK_KMH = 20.0
"""r_v = v up to this speed under the turns, then 2 * 20 - v = 40 - v."""
OFFROAD_REWARD = -100.0
"""r_r on overlap with the sidewalk (off-road)."""
OPPOSITE_LANE_REWARD = -100.0
"""r_o on overlap with the opposite lane."""
COLLISION_AGENT_REWARD = -100.0
"""r_d for a collision with another vehicle or a pedestrian."""
COLLISION_STATIC_REWARD = -50.0
"""r_d for a collision with anything else (trees, poles, ...)."""

REWARD_TERMS = ("steer", "speed", "offroad", "opposite_lane", "collision")
"""Names of the five terms, in the paper's order r_s, r_v, r_r, r_o, r_d."""

STEER_INDEX = 0
"""Position of the steer in the action (steer, throttle, brake)."""

TensorLike = torch.Tensor | float | int | bool


def _check_overlap_threshold(overlap_threshold: float) -> None:
    if not 0.0 <= overlap_threshold < 1.0:
        raise ValueError(
            f"overlap_threshold must be a fraction of the car footprint in [0, 1), "
            f"got {overlap_threshold!r}"
        )


def _check_turn_steer_dead_band(turn_steer_dead_band: float) -> None:
    if not 0.0 <= turn_steer_dead_band < 1.0:
        raise ValueError(
            f"turn_steer_dead_band must be a steer magnitude in [0, 1), "
            f"got {turn_steer_dead_band!r}"
        )


def cirl_reward_terms(
    command: TensorLike,
    steer: TensorLike,
    speed_kmh: TensorLike,
    offroad_fraction: TensorLike,
    opposite_lane_fraction: TensorLike,
    collision_vehicle: TensorLike,
    collision_pedestrian: TensorLike,
    collision_static: TensorLike,
    overlap_threshold: float = 0.0,
    turn_steer_dead_band: float = 0.0,
) -> dict[str, torch.Tensor]:
    """The five unweighted terms of CIRL's reward, elementwise over broadcastable inputs.

    Args:
        command: the command under which the action was taken (see ``Command``).
        steer: the steer of that action, in [-1, 1], positive turns right.
        speed_kmh: the speed measured after the action, in km/h.
        offroad_fraction: fraction of the car footprint on the sidewalk / off-road.
        opposite_lane_fraction: fraction of the car footprint on the opposite lane.
        collision_vehicle: a collision with a vehicle happened during the step.
        collision_pedestrian: a collision with a pedestrian happened during the step.
        collision_static: a collision with anything else happened during the step.
        overlap_threshold: overlap fractions strictly above it count as an overlap;
            0 (the paper) penalises any overlap.
        turn_steer_dead_band: a wrong-way steer under TurnLeft / TurnRight is penalised
            only beyond this magnitude; 0 (the paper) penalises any wrong-way steer.

    Returns:
        ``{"steer": r_s, "speed": r_v, "offroad": r_r, "opposite_lane": r_o,
        "collision": r_d}``, float32 tensors of the broadcast shape of the inputs.
    """
    _check_overlap_threshold(overlap_threshold)
    _check_turn_steer_dead_band(turn_steer_dead_band)
    command = torch.as_tensor(command)
    steer = torch.as_tensor(steer, dtype=torch.float32)
    speed = torch.as_tensor(speed_kmh, dtype=torch.float32)
    follow = command == Command.FOLLOW
    straight = command == Command.STRAIGHT
    left = command == Command.TURN_LEFT
    right = command == Command.TURN_RIGHT
    valid = follow | straight | left | right
    if not valid.all():
        raise ValueError(
            f"command must be one of {[int(c) for c in Command]}, "
            f"got {command[~valid].unique().tolist()}"
        )
    zero = torch.zeros((), dtype=torch.float32, device=speed.device)

    # Abnormal steer angle: a wrong-way steer for a turn (strictly the wrong sign, so
    # straight wheels are fine, or beyond a dead band: the 20 m approach under a turn
    # command is driven straight, with lane-keeping corrections of both signs), or a large
    # steer when asked to go straight. Follow is never penalised: lane following needs
    # both signs.
    band = turn_steer_dead_band
    opposite_turn = (left & (steer > band)) | (right & (steer < -band))
    wobbly_straight = straight & (steer.abs() > STRAIGHT_STEER_LIMIT)
    steer_reward = torch.where(
        opposite_turn,
        STEER_OPPOSITE_TURN_REWARD,
        torch.where(wobbly_straight, STEER_STRAIGHT_REWARD, zero),
    )

    # Speed reward: capped for lane following and straight, peaked at 20 km/h for turns.
    turn_speed = torch.where(speed <= TURN_SPEED_PEAK_KMH, speed, 2 * TURN_SPEED_PEAK_KMH - speed)
    speed_reward = torch.where(
        follow,
        speed.clamp(max=FOLLOW_SPEED_CAP_KMH),
        torch.where(straight, speed.clamp(max=STRAIGHT_SPEED_CAP_KMH), turn_speed),
    )

    offroad = torch.as_tensor(offroad_fraction) > overlap_threshold
    opposite_lane = torch.as_tensor(opposite_lane_fraction) > overlap_threshold
    # One collision penalty per step, the worst one, not a sum over kinds.
    vehicle, pedestrian, static = (
        torch.as_tensor(hit, dtype=torch.bool)
        for hit in (collision_vehicle, collision_pedestrian, collision_static)
    )
    collision_reward = torch.where(
        vehicle | pedestrian,
        COLLISION_AGENT_REWARD,
        torch.where(static, COLLISION_STATIC_REWARD, zero),
    )

    terms = {
        "steer": steer_reward,
        "speed": speed_reward,
        "offroad": torch.where(offroad, OFFROAD_REWARD, zero),
        "opposite_lane": torch.where(opposite_lane, OPPOSITE_LANE_REWARD, zero),
        "collision": collision_reward,
    }
    shape = torch.broadcast_shapes(*(term.shape for term in terms.values()))
    return {name: term.expand(shape) for name, term in terms.items()}


def _per_sample_spec(spec: Composite) -> Unbounded:
    """One float32 value per sample of ``spec``'s batch, as rewards are shaped: B + (1,)."""
    return Unbounded(shape=(*spec.shape, 1), dtype=torch.float32, device=spec.device)


def _check_term_names(option: str, names: Mapping[str, object]) -> None:
    unknown = sorted(set(names) - set(REWARD_TERMS))
    if unknown:
        raise ValueError(
            f"unknown reward term(s) {unknown} in {option}; valid terms are {list(REWARD_TERMS)}"
        )


class CIRLReward(Transform):
    """Replaces the env's reward with CIRL's command-conditioned reward.

    The steer reward and the speed reward are computed for the command and the action
    of the current tensordict (the command under which the action was taken), with the
    speed and the overlap / collision measurements of the ``"next"`` tensordict (the
    simulator measurements after the action).

    ``next["reward"]`` (float32, ``B + (1,)``) becomes
    ``scale * sum(weight_k * term_k for the enabled terms)``, and every term, weighted
    and scaled (0 when disabled), is written to ``next[(terms_key, name)]`` for logging.
    Those entries are declared in the observation spec, so they are also present
    (as zeros) after a reset and at the root after ``step_mdp``.

    Args:
        weights: per-term weight, default 1.0 for each of ``REWARD_TERMS``.
        enabled: per-term switch, default True (e.g. ``{"steer": False}`` is the paper's
            "w/o steer reward" ablation).
        scale: multiplies the whole reward (the paper's x10 and /10 ablations).
        overlap_threshold: overlap fractions strictly above it count as an overlap.
        turn_steer_dead_band: wrong-way steer magnitudes under a turn command up to it
            are not penalised.
        command_key, action_key: read from the current tensordict.
        speed_key, offroad_key, opposite_lane_key, collision_vehicle_key,
        collision_pedestrian_key, collision_static_key: read from ``"next"``;
            per-sample values of shape ``B`` or ``B + (1,)``.
        reward_key: the reward written to ``"next"``.
        terms_key: the sub-tensordict of ``"next"`` that gets the weighted terms.
    """

    def __init__(
        self,
        weights: dict[str, float] | None = None,
        enabled: dict[str, bool] | None = None,
        scale: float = 1.0,
        overlap_threshold: float = 0.0,
        turn_steer_dead_band: float = 0.0,
        *,
        command_key: NestedKey = "command",
        action_key: NestedKey = "action",
        speed_key: NestedKey = "speed",
        offroad_key: NestedKey = "offroad_fraction",
        opposite_lane_key: NestedKey = "opposite_lane_fraction",
        collision_vehicle_key: NestedKey = "collision_vehicle",
        collision_pedestrian_key: NestedKey = "collision_pedestrian",
        collision_static_key: NestedKey = "collision_static",
        reward_key: NestedKey = "reward",
        terms_key: NestedKey = "reward_terms",
    ):
        weights = dict(weights or {})
        enabled = dict(enabled or {})
        _check_term_names("weights", weights)
        _check_term_names("enabled", enabled)
        for name, weight in weights.items():
            if not math.isfinite(weight):
                raise ValueError(f"weight of reward term {name!r} must be finite, got {weight!r}")
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a finite positive number, got {scale!r}")
        _check_overlap_threshold(overlap_threshold)
        _check_turn_steer_dead_band(turn_steer_dead_band)

        measurement_keys = {
            "speed_kmh": speed_key,
            "offroad_fraction": offroad_key,
            "opposite_lane_fraction": opposite_lane_key,
            "collision_vehicle": collision_vehicle_key,
            "collision_pedestrian": collision_pedestrian_key,
            "collision_static": collision_static_key,
        }
        term_keys = {name: unravel_key((terms_key, name)) for name in REWARD_TERMS}
        super().__init__(
            in_keys=[command_key, action_key, *measurement_keys.values()],
            out_keys=[reward_key, *term_keys.values()],
        )
        self.measurement_keys = measurement_keys
        self.term_keys = term_keys
        self.command_key = unravel_key(command_key)
        self.action_key = unravel_key(action_key)
        self.reward_key = unravel_key(reward_key)
        self.overlap_threshold = overlap_threshold
        self.turn_steer_dead_band = turn_steer_dead_band
        # A disabled term keeps its entry (as zeros) so logs have the same columns.
        self.coefficients = {
            name: scale * weights.get(name, 1.0) if enabled.get(name, True) else 0.0
            for name in REWARD_TERMS
        }

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        batch_size = next_tensordict.batch_size
        # Measurements may come as B or B + (1,): both hold one value per sample.
        measurements = {
            name: next_tensordict.get(key).reshape(batch_size)
            for name, key in self.measurement_keys.items()
        }
        terms = cirl_reward_terms(
            command=tensordict.get(self.command_key).reshape(batch_size),
            steer=tensordict.get(self.action_key)[..., STEER_INDEX],
            overlap_threshold=self.overlap_threshold,
            turn_steer_dead_band=self.turn_steer_dead_band,
            **measurements,
        )
        weighted = {name: self.coefficients[name] * term for name, term in terms.items()}
        for name, term in weighted.items():
            next_tensordict.set(self.term_keys[name], term.unsqueeze(-1))
        reward = torch.stack(list(weighted.values())).sum(0)
        next_tensordict.set(self.reward_key, reward.unsqueeze(-1))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Recomputes the reward of stored transitions (root + ``"next"``), e.g. to relabel."""
        self._step(tensordict, tensordict.get("next"))
        return tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # The terms are observation entries, so a reset must provide them too.
        zeros = torch.zeros(
            (*tensordict_reset.batch_size, 1), dtype=torch.float32, device=tensordict_reset.device
        )
        for key in self.term_keys.values():
            tensordict_reset.set(key, zeros.clone())
        return tensordict_reset

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        reward_spec[self.reward_key] = _per_sample_spec(reward_spec)
        return reward_spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key in self.term_keys.values():
            observation_spec[key] = _per_sample_spec(observation_spec)
        return observation_spec
