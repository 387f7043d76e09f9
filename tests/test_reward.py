"""CIRL's reward module (paper Section 3.2): each term, the weighting, and the transform."""

from __future__ import annotations

import itertools
import math

import pytest
import torch
from _tiny_env import TinyDrivingEnv
from tensordict import TensorDictBase
from torchrl.envs import Compose, RewardSum, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cirl_trl.envs.commands import Command
from cirl_trl.transforms import REWARD_TERMS, CIRLReward, CommandOneHot, cirl_reward_terms

FOLLOW, STRAIGHT, LEFT, RIGHT = Command

# A quiet step: no overlap, no collision.
CLEAN = {
    "offroad_fraction": 0.0,
    "opposite_lane_fraction": 0.0,
    "collision_vehicle": False,
    "collision_pedestrian": False,
    "collision_static": False,
}


def terms(
    command: int = FOLLOW, steer: float = 0.0, speed_kmh: float = 0.0, **measurements
) -> dict[str, float]:
    """The terms of one sample, as Python floats."""
    out = cirl_reward_terms(command, steer, speed_kmh, **{**CLEAN, **measurements})
    return {name: value.item() for name, value in out.items()}


# --- r_s, the steer reward --------------------------------------------------------


@pytest.mark.parametrize(
    ("command", "steer", "expected"),
    [
        # Follow: the steer is never penalised.
        *((FOLLOW, s, 0.0) for s in (-1.0, -0.5, -0.2, 0.0, 0.2, 0.5, 1.0)),
        # Straight: -20 only when |s| > 0.2 (strictly).
        (STRAIGHT, 0.0, 0.0),
        (STRAIGHT, 0.2, 0.0),
        (STRAIGHT, -0.2, 0.0),
        (STRAIGHT, 0.21, -20.0),
        (STRAIGHT, -0.21, -20.0),
        (STRAIGHT, 1.0, -20.0),
        (STRAIGHT, -1.0, -20.0),
        # TurnLeft: a right steer (s > 0) is opposite to the command.
        (LEFT, -1.0, 0.0),
        (LEFT, -0.2, 0.0),
        (LEFT, 0.0, 0.0),
        (LEFT, 0.01, -15.0),
        (LEFT, 0.2, -15.0),
        (LEFT, 1.0, -15.0),
        # TurnRight: a left steer (s < 0) is opposite to the command.
        (RIGHT, 1.0, 0.0),
        (RIGHT, 0.2, 0.0),
        (RIGHT, 0.0, 0.0),
        (RIGHT, -0.01, -15.0),
        (RIGHT, -0.2, -15.0),
        (RIGHT, -1.0, -15.0),
    ],
)
def test_steer_reward(command: Command, steer: float, expected: float) -> None:
    assert terms(command, steer=steer)["steer"] == expected


# --- r_v, the speed reward (km/h) ---------------------------------------------------


@pytest.mark.parametrize(
    ("command", "speed_kmh", "expected"),
    [
        (FOLLOW, 0.0, 0.0),
        (FOLLOW, 10.0, 10.0),
        (FOLLOW, 25.0, 25.0),
        (FOLLOW, 30.0, 25.0),
        (STRAIGHT, 0.0, 0.0),
        (STRAIGHT, 30.0, 30.0),
        (STRAIGHT, 35.0, 35.0),
        (STRAIGHT, 50.0, 35.0),
        *(
            case
            for turn in (LEFT, RIGHT)
            for case in (
                (turn, 0.0, 0.0),
                (turn, 15.0, 15.0),
                (turn, 20.0, 20.0),  # the peak: v <= 20 still gives v
                (turn, 25.0, 15.0),  # 40 - v beyond
                (turn, 40.0, 0.0),
                (turn, 50.0, -10.0),
            )
        ),
    ],
)
def test_speed_reward(command: Command, speed_kmh: float, expected: float) -> None:
    assert terms(command, speed_kmh=speed_kmh)["speed"] == pytest.approx(expected)


# --- r_r, r_o: overlap with the sidewalk and the opposite lane ----------------------


@pytest.mark.parametrize(
    ("key", "term"), [("offroad_fraction", "offroad"), ("opposite_lane_fraction", "opposite_lane")]
)
@pytest.mark.parametrize(
    ("fraction", "threshold", "expected"),
    [
        (0.0, 0.0, 0.0),
        (0.01, 0.0, -100.0),  # the paper: any overlap
        (1.0, 0.0, -100.0),
        (0.3, 0.3, 0.0),  # strictly above the threshold
        (0.31, 0.3, -100.0),
    ],
)
def test_overlap_rewards(
    key: str, term: str, fraction: float, threshold: float, expected: float
) -> None:
    out = cirl_reward_terms(
        FOLLOW, 0.0, 0.0, **{**CLEAN, key: fraction}, overlap_threshold=threshold
    )
    assert out[term].item() == expected
    other = "opposite_lane" if term == "offroad" else "offroad"
    assert out[other].item() == 0.0


# --- r_d, the collision damage -----------------------------------------------------


@pytest.mark.parametrize(
    ("vehicle", "pedestrian", "static", "expected"),
    [
        (False, False, False, 0.0),
        (True, False, False, -100.0),
        (False, True, False, -100.0),
        (False, False, True, -50.0),
        # One penalty per step, the worst one: never -150 or -200.
        (True, False, True, -100.0),
        (False, True, True, -100.0),
        (True, True, False, -100.0),
        (True, True, True, -100.0),
    ],
)
def test_collision_reward(vehicle: bool, pedestrian: bool, static: bool, expected: float) -> None:
    out = terms(collision_vehicle=vehicle, collision_pedestrian=pedestrian, collision_static=static)
    assert out["collision"] == expected


# --- the pure function on batches ----------------------------------------------------


def test_batched_terms_equal_elementwise_scalar_terms() -> None:
    grid = list(
        itertools.product(
            [int(c) for c in Command],
            (-1.0, -0.2, 0.0, 0.1, 0.2, 0.5),  # steer
            (0.0, 20.0, 30.0, 45.0),  # speed, km/h
            (0.0, 0.4),  # offroad fraction
            (0.05, 0.3),  # opposite-lane fraction
            (False, True),  # vehicle collision
            (False, True),  # pedestrian collision
            (False, True),  # static collision
        )
    )
    # A 2-D batch, so that "vectorised" covers more than a flat vector.
    columns = [torch.tensor(column).reshape(8, -1) for column in zip(*grid, strict=True)]
    batched = cirl_reward_terms(*columns, overlap_threshold=0.1)
    assert set(batched) == set(REWARD_TERMS)
    scalars = [cirl_reward_terms(*sample, overlap_threshold=0.1) for sample in grid]
    for name, value in batched.items():
        assert value.shape == columns[0].shape
        assert value.dtype == torch.float32
        assert torch.equal(value.reshape(-1), torch.stack([s[name] for s in scalars])), name


def test_unknown_command_is_rejected() -> None:
    with pytest.raises(ValueError, match="got \\[7\\]"):
        cirl_reward_terms(torch.tensor([0, 7]), 0.0, 0.0, **CLEAN)


@pytest.mark.parametrize("threshold", [-0.1, 1.0, 1.5])
def test_overlap_threshold_outside_unit_interval_is_rejected(threshold: float) -> None:
    with pytest.raises(ValueError, match=f"overlap_threshold.*{threshold}"):
        cirl_reward_terms(FOLLOW, 0.0, 0.0, **CLEAN, overlap_threshold=threshold)
    with pytest.raises(ValueError, match=f"overlap_threshold.*{threshold}"):
        CIRLReward(overlap_threshold=threshold)


# --- CIRLReward's options --------------------------------------------------------------


@pytest.mark.parametrize("option", ["weights", "enabled"])
def test_unknown_term_name_is_rejected(option: str) -> None:
    value = 1.0 if option == "weights" else False
    with pytest.raises(ValueError, match=r"'lane_keeping'.*valid terms.*'opposite_lane'"):
        CIRLReward(**{option: {"speed": value, "lane_keeping": value}})


@pytest.mark.parametrize("weight", [math.nan, math.inf, -math.inf])
def test_non_finite_weight_is_rejected(weight: float) -> None:
    with pytest.raises(ValueError, match="'speed' must be finite"):
        CIRLReward(weights={"speed": weight})


@pytest.mark.parametrize("scale", [0.0, -1.0, math.nan, math.inf])
def test_bad_scale_is_rejected(scale: float) -> None:
    with pytest.raises(ValueError, match=f"scale.*{scale}"):
        CIRLReward(scale=scale)


# --- CIRLReward in a TransformedEnv ----------------------------------------------------

# (steer, throttle, brake) actions that drive the tiny env through every reward case:
# see TinyDrivingEnv for how each turns into speed, overlaps and collisions.
SCRIPTED_ACTIONS = torch.tensor(
    [
        [0.0, 0.5, 0.0],  # 25 km/h, clean
        [0.3, 0.8, 0.0],  # 40 km/h, right steer onto the sidewalk
        [-0.1, 0.4, 0.0],  # 20 km/h, left steer onto the opposite lane
        [0.0, 0.95, 0.6],  # 19 km/h, pedestrian + static collision
        [-0.5, 0.2, 0.9],  # 1 km/h, vehicle + static collision
        [0.2, 1.0, 0.0],  # 50 km/h, steer at the Straight limit
        [-0.25, 0.7, 0.55],  # 15.75 km/h, static collision only
        [0.0, 0.0, 0.0],  # standing still
    ]
)


def scripted_rollout(env: TransformedEnv) -> TensorDictBase:
    actions = iter(SCRIPTED_ACTIONS)

    # torchrl passes the whole tensordict to a policy whose only parameter is `tensordict`.
    def policy(tensordict: TensorDictBase) -> TensorDictBase:
        action = next(actions).expand(*tensordict.batch_size, 3).clone()
        return tensordict.set("action", action)

    return env.rollout(len(SCRIPTED_ACTIONS), policy=policy)


def expected_terms(rollout: TensorDictBase, command_from: str = "root") -> dict[str, torch.Tensor]:
    """The unweighted terms recomputed from a rollout, shaped like its rewards."""
    next_ = rollout["next"]
    command_td = rollout if command_from == "root" else next_

    def per_sample(key: str) -> torch.Tensor:
        return next_[key].reshape(rollout.shape)

    out = cirl_reward_terms(
        command=command_td["command"],
        steer=rollout["action"][..., 0],
        speed_kmh=per_sample("speed"),
        offroad_fraction=per_sample("offroad_fraction"),
        opposite_lane_fraction=per_sample("opposite_lane_fraction"),
        collision_vehicle=per_sample("collision_vehicle"),
        collision_pedestrian=per_sample("collision_pedestrian"),
        collision_static=per_sample("collision_static"),
    )
    return {name: value.unsqueeze(-1) for name, value in out.items()}


def make_env(batch_size=(), measurement_shape=(1,), **reward_options) -> TransformedEnv:
    return TransformedEnv(
        TinyDrivingEnv(batch_size, measurement_shape),
        Compose(CommandOneHot(), CIRLReward(**reward_options)),
    )


@pytest.mark.parametrize("batch_size", [(), (2,)])
@pytest.mark.parametrize("measurement_shape", [(), (1,)])
def test_specs_match_rollout(
    batch_size: tuple[int, ...], measurement_shape: tuple[int, ...]
) -> None:
    env = make_env(batch_size, measurement_shape)
    check_env_specs(env)
    assert env.reward_keys == ["reward"]
    assert env.full_reward_spec["reward"].shape == (*batch_size, 1)
    assert env.full_reward_spec["reward"].dtype == torch.float32
    for name in REWARD_TERMS:
        assert env.observation_spec["reward_terms", name].shape == (*batch_size, 1)


@pytest.mark.parametrize("batch_size", [(), (2,)])
@pytest.mark.parametrize("measurement_shape", [(), (1,)])
def test_rollout_reward_is_the_sum_of_the_paper_terms(
    batch_size: tuple[int, ...], measurement_shape: tuple[int, ...]
) -> None:
    rollout = scripted_rollout(make_env(batch_size, measurement_shape))
    expected = expected_terms(rollout)
    reward = rollout["next", "reward"]
    assert reward.dtype == torch.float32
    assert torch.allclose(reward, sum(expected.values()))
    for name in REWARD_TERMS:
        assert torch.equal(rollout["next", "reward_terms", name], expected[name])
    # The script reaches every non-zero case of the measurement terms.
    assert {-100.0, -50.0} <= set(expected["collision"].unique().tolist())
    assert (expected["offroad"] == -100).any() and (expected["opposite_lane"] == -100).any()
    # The command is the one the action was taken under, not the next observation's.
    assert not torch.allclose(reward, sum(expected_terms(rollout, command_from="next").values()))


def test_reset_writes_zero_terms_and_no_reward() -> None:
    data = make_env((2,)).reset()
    assert "reward" not in data
    for name in REWARD_TERMS:
        assert torch.equal(data["reward_terms", name], torch.zeros(2, 1))


def test_weights_switches_and_scale() -> None:
    env = make_env(
        (2,), weights={"speed": 0.5, "collision": 2.0}, enabled={"steer": False}, scale=10.0
    )
    rollout = scripted_rollout(env)
    raw = expected_terms(rollout)
    coefficients = {
        "steer": 0.0,
        "speed": 5.0,
        "offroad": 10.0,
        "opposite_lane": 10.0,
        "collision": 20.0,
    }
    logged = rollout["next", "reward_terms"]
    for name, coefficient in coefficients.items():
        assert torch.allclose(logged[name], coefficient * raw[name])
    assert (raw["steer"] != 0).any()  # switched off, not merely absent from the script
    assert torch.allclose(rollout["next", "reward"], sum(logged[name] for name in REWARD_TERMS))


def test_forward_relabels_stored_transitions() -> None:
    rollout = scripted_rollout(make_env((2,)))
    reward = rollout["next", "reward"].clone()
    relabelled = CIRLReward(scale=0.1)(rollout.clone())
    assert torch.allclose(relabelled["next", "reward"], 0.1 * reward)


def test_episode_reward_sums_the_cirl_reward() -> None:
    env = make_env((2,)).append_transform(RewardSum())
    check_env_specs(env)
    rollout = scripted_rollout(env)
    assert torch.allclose(
        rollout["next", "episode_reward"][..., -1, :], rollout["next", "reward"].sum(-2)
    )


@pytest.mark.parametrize("command, steer, expected", [
    (LEFT, 0.19, 0.0), (LEFT, 0.21, -15.0), (RIGHT, -0.19, 0.0), (RIGHT, -0.21, -15.0),
    (LEFT, -0.5, 0.0), (RIGHT, 0.5, 0.0), (STRAIGHT, 0.21, -20.0), (FOLLOW, 0.9, 0.0),
])
def test_a_turn_steer_dead_band_forgives_small_wrong_way_steers_only(command, steer, expected):
    out = cirl_reward_terms(command, steer, 10.0, **CLEAN, turn_steer_dead_band=0.2)
    assert out["steer"].item() == expected


@pytest.mark.parametrize("band", [-0.1, 1.0])
def test_a_turn_steer_dead_band_outside_unit_interval_is_rejected(band: float) -> None:
    with pytest.raises(ValueError, match=f"turn_steer_dead_band.*{band}"):
        CIRLReward(turn_steer_dead_band=band)
