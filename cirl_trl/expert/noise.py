"""Noise injection, as in conditional imitation learning (Codevilla et al., 2018).

For a configurable fraction of the driving time the car's steer is pushed by a
temporally correlated perturbation: a triangular impulse (ramping up, then down) of
random sign, peak and duration. The executed ``action`` carries it; the recorded label
stays the expert's action, which is then the correction that brings the car back, and
every perturbed step is flagged (``perturbed``) so training can leave those steps out.

``StopPerturbation`` does the same for the speed: now and then it brakes the car to a
standstill wherever it is and holds it there, so that the unperturbed steps after it are
the expert pulling away from rest, under whatever command and in whatever place the stop
fell (the inertia problem of imitation: the demonstrations' own stops are nearly all
waits with the throttle closed, their starts from rest one per episode).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from cirl_trl.envs.town_env import POLICY_HZ


class SteeringPerturbation(TensorDictModuleBase):
    """The collection policy: the expert's action, with steering perturbations injected.

    Args:
        fraction: long-run fraction of steps under perturbation, in [0, 1).
        duration_s: (min, max) duration of one perturbation [s].
        peak_steer: (min, max) peak of the perturbation, in steer units (of [-1, 1]).
        policy_frequency: policy steps per second [Hz].

    Its randomness comes from the env (the first three of the uniform ``expert_draws`` of
    each env and step, see ``ExpertTownEnv``), so it follows the env seeds in every
    collector process.
    """

    def __init__(self, fraction: float = 0.15, duration_s: tuple[float, float] = (0.5, 2.0),
                 peak_steer: tuple[float, float] = (0.2, 0.6),
                 policy_frequency: float = POLICY_HZ) -> None:
        super().__init__()
        if not 0.0 <= fraction < 1.0:
            raise ValueError(f"perturbation fraction={fraction} must be in [0, 1)")
        for name, (low, high) in (("duration_s", duration_s), ("peak_steer", peak_steer)):
            if not 0.0 < low <= high:
                raise ValueError(f"{name}=({low}, {high}) must satisfy 0 < min <= max")
        self.in_keys = ["expert_action", "expert_draws", "is_init"]
        self.out_keys = ["action", "perturbed"]
        self.fraction = fraction
        self.steps = (max(1, round(duration_s[0] * policy_frequency)),
                      max(1, round(duration_s[1] * policy_frequency)))
        self.peak_steer = peak_steer
        mean_steps = (self.steps[0] + self.steps[1]) / 2
        # a perturbation starts with this chance on a free step, so that on average
        # fraction = mean_steps / (mean_steps + mean_gap)
        self.start_chance = 0.0 if fraction == 0 else 1.0 / (mean_steps * (1 - fraction)
                                                              / fraction + 1.0)
        self._remaining: torch.Tensor | None = None
        self._length = self._peak = None

    def _state(self, batch: int) -> None:
        if self._remaining is None or self._remaining.shape[0] != batch:
            self._remaining = torch.zeros(batch, dtype=torch.long)
            self._length = torch.ones(batch, dtype=torch.long)
            self._peak = torch.zeros(batch)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        expert = tensordict.get("expert_action")
        flat = expert.reshape(-1, 3)
        self._state(flat.shape[0])
        remaining = self._remaining
        init = tensordict.get("is_init", None)
        if init is not None:  # a new episode starts unperturbed
            remaining[init.reshape(-1)] = 0
        draws = tensordict.get("expert_draws").reshape(flat.shape[0], -1)[:, :3]
        start = (remaining == 0) & (draws[:, 0] < self.start_chance)
        if start.any():
            lo, hi = self.steps
            self._length[start] = (lo + (draws[start, 1] * (hi - lo + 1)).long()).clamp(max=hi)
            # the third draw gives the sign (below or above 1/2) and the peak's size
            side = draws[start, 2] * 2
            low, high = self.peak_steer
            sign = torch.where(side < 1, -1.0, 1.0)
            self._peak[start] = sign * (low + (high - low) * (side % 1))
            remaining[start] = self._length[start]
        active = remaining > 0
        # triangular impulse: 0 at both ends, the peak half-way through
        t = (self._length - remaining + 0.5) / self._length
        push = torch.where(active, self._peak * (1 - (2 * t - 1).abs()), 0.0)
        action = flat.clone()
        action[:, 0] = (flat[:, 0] + push).clamp(-1.0, 1.0)
        remaining.sub_(active.long())
        tensordict.set("action", action.reshape(expert.shape))
        tensordict.set("perturbed", active.reshape(expert.shape[:-1]))
        return tensordict


class StopPerturbation(TensorDictModuleBase):
    """Induced stops on top of the collection policy: brake to a standstill, hold, release.

    Args:
        every_s: mean driving time between two stops [s]; 0 turns the stops off.
        hold_s: (min, max) time the car stands still before it is released [s].
        min_speed_kmh: a stop starts only above this speed, so that it is a stop from
            driving and not a longer wait where the expert already stands.
        policy_frequency: policy steps per second [Hz].

    Every step of a stop (braking and holding) is flagged ``perturbed``, as the expert's
    reason to stand is not in the frame; the first unperturbed step after it is a start
    from rest. It reads the executed ``action`` and ``perturbed`` of the module before it
    (``SteeringPerturbation``) and the last two of the ``expert_draws``.
    """

    STOPPED_KMH = 0.5
    """[km/h] below this the car counts as standing, and the hold begins."""

    def __init__(self, every_s: float = 20.0, hold_s: tuple[float, float] = (0.5, 3.0),
                 min_speed_kmh: float = 10.0, policy_frequency: float = POLICY_HZ) -> None:
        super().__init__()
        if not (isinstance(every_s, (int, float)) and every_s >= 0):
            raise ValueError(f"stops every_s={every_s!r} must be a number of seconds >= 0 "
                             f"(0: no stops)")
        low, high = hold_s
        if not 0.0 < low <= high:
            raise ValueError(f"stops hold_s=({low}, {high}) must satisfy 0 < min <= max")
        if min_speed_kmh < 0:
            raise ValueError(f"stops min_speed_kmh={min_speed_kmh} must be >= 0")
        self.in_keys = ["action", "perturbed", "speed", "expert_draws", "is_init"]
        self.out_keys = ["action", "perturbed"]
        self.start_chance = 0.0 if every_s == 0 else min(1.0, 1.0 / (every_s * policy_frequency))
        self.hold_steps = (max(1, round(low * policy_frequency)),
                           max(1, round(high * policy_frequency)))
        self.min_speed_kmh = float(min_speed_kmh)
        # per env: braking to a stop, and the hold's steps left (counted once it stands)
        self._braking: torch.Tensor | None = None
        self._hold: torch.Tensor | None = None

    def _state(self, batch: int) -> None:
        if self._braking is None or self._braking.shape[0] != batch:
            self._braking = torch.zeros(batch, dtype=torch.bool)
            self._hold = torch.zeros(batch, dtype=torch.long)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        flat = action.reshape(-1, 3).clone()
        n = flat.shape[0]
        self._state(n)
        braking, hold = self._braking, self._hold
        init = tensordict.get("is_init", None)
        if init is not None:  # a new episode starts without a stop
            braking[init.reshape(-1)] = False
            hold[init.reshape(-1)] = 0
        speed_kmh = tensordict.get("speed").reshape(n)
        draws = tensordict.get("expert_draws").reshape(n, -1)[:, -2:]
        start = ~braking & (speed_kmh > self.min_speed_kmh) & (draws[:, 0] < self.start_chance)
        if start.any():
            lo, hi = self.hold_steps
            braking[start] = True
            hold[start] = (lo + (draws[start, 1] * (hi - lo + 1)).long()).clamp(max=hi)
        active = braking.clone()
        # the hold counts down once the car stands; the step that reaches 0 is the release
        standing = braking & (speed_kmh < self.STOPPED_KMH)
        hold.sub_(standing.long())
        braking &= hold > 0
        flat[active, 1] = 0.0
        flat[active, 2] = 1.0
        perturbed = tensordict.get("perturbed").reshape(n) | active
        tensordict.set("action", flat.reshape(action.shape))
        tensordict.set("perturbed", perturbed.reshape(action.shape[:-1]))
        return tensordict
