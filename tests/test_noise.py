"""The collection policy's noise: SteeringPerturbation (how much, how long, what shape, what
sign, what it leaves alone, that it follows the env's draws and so the env seeds) and
StopPerturbation (brake to a standstill, hold, release: the starts from rest)."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs import InitTracker, TransformedEnv

from cirl_trl.envs.torchrl_env import TownBatchEnv
from cirl_trl.expert.env import ExpertTownEnv
from cirl_trl.expert.noise import SteeringPerturbation, StopPerturbation

HZ = 10.0


def _drive(module: SteeringPerturbation, draws: torch.Tensor, expert: torch.Tensor | None = None,
           is_init: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Feed ``draws`` (T, N, 3) step by step; the actions (T, N, 3) and flags (T, N)."""
    steps, envs, _ = draws.shape
    if expert is None:
        expert = torch.zeros(steps, envs, 3)
    if is_init is None:
        is_init = torch.zeros(steps, envs, 1, dtype=torch.bool)
        is_init[0] = True
    actions, flags = [], []
    for t in range(steps):
        td = TensorDict({"expert_action": expert[t].clone(), "expert_draws": draws[t].clone(),
                         "is_init": is_init[t].clone()}, batch_size=[envs])
        out = module(td)
        actions.append(out.get("action").clone())
        flags.append(out.get("perturbed").clone())
    return torch.stack(actions), torch.stack(flags)


def _uniform(steps: int, envs: int, seed: int) -> torch.Tensor:
    return torch.rand(steps, envs, 3, generator=torch.Generator().manual_seed(seed))


def _isolated_draws(steps: int, envs: int, every: int, seed: int) -> torch.Tensor:
    """Uniform draws, except that a perturbation starts exactly every ``every`` steps (the
    first draw is 0 there and 1 elsewhere), so perturbations never touch each other."""
    draws = _uniform(steps, envs, seed)
    draws[:, :, 0] = 1.0
    draws[::every, :, 0] = 0.0
    return draws


def _runs(flags: torch.Tensor) -> list[tuple[int, int, int]]:
    """(env, first step, length) of every run of True along time in ``flags`` (T, N)."""
    runs = []
    for env in range(flags.shape[1]):
        column = flags[:, env].tolist()
        t = 0
        while t < len(column):
            if column[t]:
                start = t
                while t < len(column) and column[t]:
                    t += 1
                runs.append((env, start, t - start))
            else:
                t += 1
    return runs


@pytest.mark.parametrize("fraction", [0.1, 0.3])
def test_perturbed_fraction_matches_the_configured_one(fraction):
    module = SteeringPerturbation(fraction=fraction)
    actions, flags = _drive(module, _uniform(1000, 20, seed=1))  # 20,000 steps
    assert flags.float().mean().item() == pytest.approx(fraction, abs=0.03)
    # the label is untouched, the executed steer carries the push exactly where flagged
    assert torch.equal(actions[..., 0] != 0, flags)


def test_fraction_zero_never_perturbs():
    actions, flags = _drive(SteeringPerturbation(fraction=0.0), _uniform(1000, 20, seed=2))
    assert not flags.any()
    assert torch.equal(actions, torch.zeros_like(actions))


@pytest.mark.parametrize(("duration_s", "peak_steer"),
                         [((0.5, 2.0), (0.2, 0.6)), ((0.3, 0.8), (0.05, 0.1))])
def test_duration_shape_peak_and_sign_of_each_perturbation(duration_s, peak_steer):
    lo, hi = round(duration_s[0] * HZ), round(duration_s[1] * HZ)
    module = SteeringPerturbation(fraction=0.2, duration_s=duration_s, peak_steer=peak_steer)
    actions, flags = _drive(module, _isolated_draws(1000, 40, every=hi + 5, seed=3))
    push = actions[..., 0]  # the expert steers straight: the executed steer is the push
    runs = _runs(flags)
    assert len(runs) > 1000
    lengths = [length for _, _, length in runs]
    assert min(lengths) == lo and max(lengths) == hi  # every duration in range, both ends hit
    signs = []
    for env, start, length in runs:
        p = push[start:start + length, env]
        if start + length < push.shape[0]:
            assert push[start + length, env] == 0  # nothing once it is over
        sign = torch.sign(p[0]).item()
        assert sign != 0 and torch.all(torch.sign(p) == sign)
        signs.append(sign)
        a = p.abs()
        # symmetric and unimodal: rises to the middle, then falls
        torch.testing.assert_close(a, a.flip(0), atol=1e-6, rtol=0)
        half = (length + 1) // 2
        assert torch.all(a[1:half] >= a[: half - 1] - 1e-6)
        if length >= 2:
            # the samples lie on a triangle that is 0 half a step before the first and half
            # a step after the last step, with its apex half-way through
            slope = (a[1] - a[0]).item()
            assert a[0].item() - slope / 2 == pytest.approx(0.0, abs=1e-5)
            apex = a[half - 1].item() + (slope / 2 if length % 2 == 0 else 0.0)
        else:
            apex = a[0].item()
        assert peak_steer[0] - 1e-5 <= apex <= peak_steer[1] + 1e-5
        assert a.max().item() <= peak_steer[1] + 1e-6
    # both signs about equally often: within 3 binomial standard deviations of n / 2
    n, positive = len(signs), signs.count(1.0)
    assert abs(positive - n / 2) <= 3 * math.sqrt(n) / 2


def test_steer_is_clamped_throttle_and_brake_untouched():
    steps, envs = 400, 30
    gen = torch.Generator().manual_seed(4)
    expert = torch.rand(steps, envs, 3, generator=gen)
    expert[..., 0] = torch.where(torch.rand(steps, envs, generator=gen) < 0.5, -0.95, 0.95)
    module = SteeringPerturbation(fraction=0.5, peak_steer=(0.5, 0.6))
    actions, flags = _drive(module, _uniform(steps, envs, seed=5), expert)
    steer = actions[..., 0]
    assert steer.min() >= -1.0 and steer.max() <= 1.0
    assert (steer == 1.0).any() and (steer == -1.0).any()  # the clamp was needed
    assert torch.equal(actions[..., 1:], expert[..., 1:])
    assert torch.equal(steer[~flags], expert[..., 0][~flags])
    assert flags.any()


def test_is_init_ends_a_perturbation_at_once():
    steps = 12
    draws = torch.full((steps, 2, 3), 0.999)  # the longest perturbation, ...
    draws[0, :, 0] = 0.0  # ... starting at step 0 in both envs; no other start
    is_init = torch.zeros(steps, 2, 1, dtype=torch.bool)
    is_init[0] = True
    is_init[4, 0] = True  # env 0 starts a new episode at step 4
    actions, flags = _drive(SteeringPerturbation(fraction=0.2), draws, is_init=is_init)
    assert flags[:4].all()
    assert not flags[4:, 0].any() and torch.all(actions[4:, 0, 0] == 0)
    assert flags[4:, 1].all()  # the other env is not affected


def test_same_draws_same_output():
    draws = _uniform(500, 8, seed=6)
    expert = torch.rand(500, 8, 3, generator=torch.Generator().manual_seed(7)) * 2 - 1
    first = _drive(SteeringPerturbation(fraction=0.3), draws, expert)
    second = _drive(SteeringPerturbation(fraction=0.3), draws, expert)
    assert torch.equal(first[0], second[0]) and torch.equal(first[1], second[1])
    other = _drive(SteeringPerturbation(fraction=0.3), _uniform(500, 8, seed=8), expert)
    assert not torch.equal(first[1], other[1])


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"fraction": 1.0}, "fraction"),
    ({"fraction": -0.1}, "fraction"),
    ({"duration_s": (2.0, 1.0)}, "duration_s"),
    ({"peak_steer": (0.0, 0.5)}, "peak_steer"),
])
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SteeringPerturbation(**kwargs)


def _rollout(seed: int, steps: int = 40) -> TensorDict:
    env = TransformedEnv(ExpertTownEnv({"town": "town1", "task": "navigation"}, num_envs=2),
                         InitTracker())
    env.set_seed(seed)
    return env.rollout(steps, policy=SteeringPerturbation(fraction=0.3),
                       break_when_any_done=False)


def test_real_rollout_is_reproducible_from_the_env_seed():
    first, second, other = _rollout(11), _rollout(11), _rollout(12)
    assert first.batch_size == (2, 40)
    assert torch.equal(first.get("action"), second.get("action"))
    assert torch.equal(first.get("perturbed"), second.get("perturbed"))
    assert not torch.equal(first.get("expert_draws"), other.get("expert_draws"))
    # the invariants hold in the real env too
    action, expert, flags = first.get("action"), first.get("expert_action"), first.get("perturbed")
    assert flags.any()
    assert torch.equal(action[..., 1:], expert[..., 1:])
    assert torch.equal(action[..., 0][~flags], expert[..., 0][~flags])
    assert action[..., 0].abs().max() <= 1.0


def _stop_step(module: StopPerturbation, speed_kmh: float, draws: tuple[float, float],
               init: bool = False) -> tuple[list[float], bool]:
    """One env, one step of the expert at full throttle: the executed action and the flag."""
    td = TensorDict({"action": torch.tensor([[0.5, 1.0, 0.0]]),
                     "perturbed": torch.tensor([False]), "speed": torch.tensor([[speed_kmh]]),
                     "expert_draws": torch.tensor([[0.5, 0.5, 0.5, *draws]]),
                     "is_init": torch.tensor([[init]])}, batch_size=[1])
    out = module(td)
    return out.get("action")[0].tolist(), bool(out.get("perturbed")[0])


def test_a_stop_brakes_to_a_standstill_holds_and_releases():
    # hold_s (0.3, 0.3): three standing steps at 10 Hz, whatever the draw
    module = StopPerturbation(every_s=1.0, hold_s=(0.3, 0.3), min_speed_kmh=10.0)
    never = (1.0, 0.0)  # a first draw of 1 never starts a stop
    assert _stop_step(module, 30.0, never) == ([0.5, 1.0, 0.0], False)
    assert _stop_step(module, 5.0, (0.0, 0.0)) == ([0.5, 1.0, 0.0], False)  # too slow to start
    # it starts: brake, throttle closed, the steer left alone, flagged, while the car slows
    for speed_kmh in (30.0, 20.0, 8.0, 1.0):
        assert _stop_step(module, speed_kmh, (0.0, 0.0) if speed_kmh == 30 else never) == (
            [0.5, 0.0, 1.0], True)
    for _ in range(3):  # standing: the hold counts down, no new stop can start
        assert _stop_step(module, 0.0, (0.0, 0.0)) == ([0.5, 0.0, 1.0], True)
    # released: the expert's own action, unflagged, at rest
    assert _stop_step(module, 0.0, never) == ([0.5, 1.0, 0.0], False)


def test_a_new_episode_ends_a_stop_and_every_s_zero_never_stops():
    module = StopPerturbation(every_s=1.0, hold_s=(2.0, 2.0))
    assert _stop_step(module, 30.0, (0.0, 0.0))[1]
    assert _stop_step(module, 0.0, (1.0, 0.0), init=True) == ([0.5, 1.0, 0.0], False)
    off = StopPerturbation(every_s=0.0)
    assert not any(_stop_step(off, 30.0, (0.0, 0.0))[1] for _ in range(50))


def test_hold_lengths_span_the_configured_range():
    lo, hi = 5, 30  # hold_s (0.5, 3.0) at 10 Hz
    holds = []
    for draw in torch.linspace(0, 0.999, 60).tolist():
        module = StopPerturbation(every_s=1.0, hold_s=(0.5, 3.0))
        _stop_step(module, 30.0, (0.0, draw))
        steps = 0
        while _stop_step(module, 0.0, (1.0, 0.0))[1]:
            steps += 1
        holds.append(steps)
    assert min(holds) == lo and max(holds) == hi


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"every_s": -1.0}, "every_s"),
    ({"hold_s": (3.0, 1.0)}, "hold_s"),
    ({"hold_s": (0.0, 1.0)}, "hold_s"),
    ({"min_speed_kmh": -5.0}, "min_speed_kmh"),
])
def test_bad_stop_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        StopPerturbation(**kwargs)


def test_real_rollout_with_stops_has_starts_from_rest():
    env = TransformedEnv(ExpertTownEnv({"town": "town1", "task": "navigation"}, num_envs=2),
                         InitTracker())
    env.set_seed(3)
    policy = TensorDictSequential(SteeringPerturbation(fraction=0.15),
                                  StopPerturbation(every_s=5.0))
    rollout = env.rollout(400, policy=policy, break_when_any_done=False)
    flags, speed_kmh = rollout.get("perturbed"), rollout.get("speed")[..., 0]
    expert = rollout.get("expert_action")
    starts = flags[:, :-1] & ~flags[:, 1:] & (speed_kmh[:, 1:] < 1.0)
    assert starts.sum() >= 4
    # at those starts the expert pulls away: its throttle is open
    assert torch.all(expert[:, 1:][starts][:, 1] > 0.2)
    stopping = flags & (rollout.get("action")[..., 2] == 1.0)
    assert stopping.any() and torch.all(rollout.get("action")[..., 1][stopping] == 0.0)


def test_the_noise_draws_leave_the_traffic_alone():
    # the autopilot is scored through ExpertTownEnv, a learned policy through TownBatchEnv:
    # with the same seeds and actions both must drive the same episode, traffic included
    config = {"town": "town1", "task": "navigation_dynamic", "pose_index": 3}
    expert = ExpertTownEnv(config, num_envs=1)
    expert.set_seed(5)
    td, actions, images = expert.reset(), [], []
    for _ in range(120):
        td.set("action", td.get("expert_action"))
        actions.append(td.get("action").clone())
        td = expert.step(td).get("next")
        images.append(td.get("image"))
    plain = TownBatchEnv(config, num_envs=1)
    plain.set_seed(5)
    td = plain.reset()
    for action, image in zip(actions, images, strict=True):
        td.set("action", action)
        td = plain.step(td).get("next")
        assert torch.equal(td.get("image"), image)
