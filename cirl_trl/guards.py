"""Numerical guards: a NaN or an Inf never trains on silently.

A non-finite loss or gradient stops the run with the step and the term named
(``nonfinite: stop``, the default) or skips that batch's update (``nonfinite: skip``),
stopping anyway after ``MAX_SKIPS_IN_A_ROW`` skipped batches in a row. A non-finite
action always stops: it would be driven before anything could skip it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from cirl_trl.errors import NumericalError

MAX_SKIPS_IN_A_ROW = 100
NONFINITE_POLICIES = ("stop", "skip")


def gradient_norm(parameters: Iterable[torch.nn.Parameter]) -> torch.Tensor:
    """The total L2 norm of the parameters' gradients (0 where none has one)."""
    grads = [p.grad for p in parameters if p.grad is not None]
    return torch.nn.utils.get_total_norm(grads) if grads else torch.zeros(())


class FiniteGuard:
    """Checks the terms of each update; ``stage`` names the run in the messages."""

    def __init__(self, policy: str, stage: str) -> None:
        if policy not in NONFINITE_POLICIES:
            raise ValueError(f"nonfinite={policy!r}: must be one of "
                             f"{', '.join(NONFINITE_POLICIES)}")
        self.policy, self.stage = policy, stage
        self.skipped = 0
        self._in_a_row = 0

    def ok(self, step: int, terms: Mapping[str, torch.Tensor]) -> bool:
        """True where every term (a scalar tensor) is finite; False where this batch is to
        be skipped."""
        # one check of them all (each check waits for the value); names only on trouble
        if bool(torch.isfinite(torch.stack([v.detach().reshape(()) for v in terms.values()]))
                .all()):
            self._in_a_row = 0
            return True
        bad = [name for name, value in terms.items() if not bool(torch.isfinite(value).all())]
        message = f"{self.stage} step {step}: {', '.join(bad)} is not finite"
        if self.policy == "stop":
            raise NumericalError(f"{message}; the run stopped (nonfinite=skip skips such "
                                 "batches instead)")
        self.skipped += 1
        self._in_a_row += 1
        if self._in_a_row >= MAX_SKIPS_IN_A_ROW:
            raise NumericalError(f"{message}, {self._in_a_row} batches in a row: the run "
                                 "stopped")
        return False


class FiniteActions(TensorDictModuleBase):
    """Raises NumericalError on a non-finite action; placed last in a collecting policy."""

    def __init__(self, action_key: str = "action") -> None:
        super().__init__()
        self.in_keys = self.out_keys = [action_key]
        self.action_key = action_key
        self.frames = 0  # set by the trainer, for the message

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        rows = action.reshape(-1, action.shape[-1])
        bad = ~torch.isfinite(rows).all(-1)
        if bool(bad.any()):
            raise NumericalError(f"frame {self.frames}: the policy's action is not finite "
                                 f"({rows[bad][0].tolist()})")
        return tensordict
