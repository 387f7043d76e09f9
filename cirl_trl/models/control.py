"""CIL's agent: the rules its released driving agent applies to the network's controls.

Codevilla et al.'s agent (carla-simulator/imitation-learning, ``agents/imitation/
imitation_learning.py``, the one their CoRL2017 figures come from) does not drive the raw
branch output. It releases a faint brake ("fake braking"), drops the brake where the
throttle is larger, cuts the throttle above 10 m/s, and, where the car stands but the
speed-prediction head says the scene is one to drive in, adds throttle and releases the
brake ("avoid stopping": CIL's answer to a car that learnt to stand at rest).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from numbers import Real
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey

CONTROLS = ("cil", "raw")
"""``control=``: cil, the actor's controls through ``CILControl``; raw, as the net outputs them."""
CIL_RULES: dict[str, float] = {
    "brake_dead_band": 0.1,            # a brake below it is released ("fake braking")
    "speed_limit_kmh": 36.0,           # 10 m/s: no throttle above it unless braking
    "stopped_below_kmh": 7.2,          # 2 m/s: the car counts as stopped
    "predicted_above_kmh": 10.8,       # 3 m/s: the speed head says the scene is to drive in
    "restart_speed_kmh": 20.16,        # 5.6 m/s: throttle += (this - speed) / 90 km/h
}
"""The released CIL agent's numbers (in m/s there, in km/h here)."""
_SPEED_NORM_KMH = 90.0  # CIL's speed normalisation: 25 m/s
IMITATION_SPEED_HEAD = ("il", "cirl")
"""Methods whose actors carry an imitation-trained speed head, which CIL's rules read; the
RL baselines from scratch (``rl_scratch``, ``rl_a3c``) always drive raw."""


def _rules(rules: Mapping[str, Any]) -> dict[str, float]:
    unknown = sorted(set(rules) - set(CIL_RULES))
    if unknown:
        raise ValueError(f"unknown control rule(s) {unknown}; allowed: {sorted(CIL_RULES)}")
    out = {**CIL_RULES, **rules}
    for name, value in out.items():
        if (not isinstance(value, Real) or isinstance(value, bool) or not math.isfinite(value)
                or value < 0):
            raise ValueError(f"control rule {name} must be a number >= 0, got {value!r}")
    return {k: float(v) for k, v in out.items()}


class CILControl(TensorDictModuleBase):
    """Reads the actor's action, the speed and the predicted speed; rewrites the action.

    Args:
        rules: replacements for ``CIL_RULES`` entries.
        action_key, speed_key, speed_pred_key: the (steer, throttle, brake) action, the
            measured speed [km/h] and the actor's predicted speed [km/h].
    """

    def __init__(self, rules: Mapping[str, Any] | None = None, action_key: NestedKey = "action",
                 speed_key: NestedKey = "speed",
                 speed_pred_key: NestedKey = "speed_pred") -> None:
        super().__init__()
        self.rules = _rules(rules or {})
        self.action_key, self.speed_key, self.speed_pred_key = (action_key, speed_key,
                                                                speed_pred_key)
        self.in_keys = [action_key, speed_key, speed_pred_key]
        self.out_keys = [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        speed = tensordict.get(self.speed_key).to(action.dtype).reshape(action.shape[:-1])
        speed_pred = tensordict.get(self.speed_pred_key).to(action.dtype).reshape(speed.shape)
        r = self.rules
        steer, throttle, brake = action.unbind(-1)
        # in the order of CIL's agent: avoid stopping, then the brake, then the speed limit
        restart = (speed < r["stopped_below_kmh"]) & (speed_pred > r["predicted_above_kmh"])
        throttle = torch.where(
            restart, throttle + (r["restart_speed_kmh"] - speed) / _SPEED_NORM_KMH, throttle)
        zero = torch.zeros_like(brake)
        brake = torch.where(restart | (brake < r["brake_dead_band"]) | (throttle > brake),
                            zero, brake)
        throttle = torch.where((speed > r["speed_limit_kmh"]) & (brake == 0), zero, throttle)
        tensordict.set(self.action_key, torch.stack([steer, throttle.clamp(0.0, 1.0), brake], -1))
        return tensordict


def method_control(method: str, control: str) -> str:
    """The control a ``method``'s actor drives with when ``control`` is asked for: raw for
    a speed head no stage trained (CIL's rules would read noise)."""
    if control not in CONTROLS:
        raise ValueError(f"control={control!r}: choose one of {list(CONTROLS)}")
    return control if method in IMITATION_SPEED_HEAD else "raw"


def with_control(actor: TensorDictModuleBase, control: str) -> TensorDictModuleBase:
    """``actor`` (writing ``action`` and ``speed_pred``) as the agent ``control`` names."""
    if control not in CONTROLS:
        raise ValueError(f"control={control!r}: choose one of {list(CONTROLS)}")
    return TensorDictSequential(actor, CILControl()) if control == "cil" else actor
