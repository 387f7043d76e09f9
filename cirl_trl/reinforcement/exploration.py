"""CIRL's exploration: an Ornstein-Uhlenbeck process per action dimension, decaying to zero.

The paper: mu = (0, 0.15, 0.5) and sigma = (0.02, 0.05, 0) for (steer, throttle, brake),
added to the actor's action, "exploration rate linearly decreased to zero over the course
of training". torchrl's ``OrnsteinUhlenbeckProcessModule`` takes tensors for mu and sigma
(broadcast over the action's last dimension), so it runs the paper's process as it is,
given ``dt=1``: its default ``dt=0.01`` would shrink the pull towards mu and the
per-step noise 100-fold and 10-fold. With ``dt=1`` one policy step is one OU step:

    x_{t+1} = x_t + theta (mu - x_t) + sigma N(0, 1),   action = clamp(pi(o) + eps_t x_t)

so x_t settles around mu with standard deviation sigma / sqrt(theta (2 - theta)) and
lag-1 autocorrelation 1 - theta; eps_t goes linearly from 1 to 0 over the run. The process
restarts from ``x0`` at every episode start (torchrl's ``is_init``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import TensorSpec
from torchrl.modules import OrnsteinUhlenbeckProcessModule

PAPER_OU_MU = (0.0, 0.15, 0.5)
"""OU means for (steer, throttle, brake), Liang et al. 2018, implementation settings."""
PAPER_OU_SIGMA = (0.02, 0.05, 0.0)
"""OU noise scales for (steer, throttle, brake)."""


def _per_dimension(name: str, value: float | Sequence[float], dims: int,
                   minimum: float | None = None) -> torch.Tensor:
    """``value`` (one number or one per action dimension) as a (dims,) float tensor."""
    values = [value] * dims if isinstance(value, (int, float)) else list(value)
    if len(values) != dims or not all(isinstance(v, (int, float)) and math.isfinite(v)
                                      for v in values):
        raise ValueError(f"{name} must be a finite number or {dims} finite numbers (one per "
                         f"action dimension), got {value!r}")
    if minimum is not None and min(values) < minimum:
        raise ValueError(f"{name} must be >= {minimum} in every dimension, got {value!r}")
    return torch.tensor(values, dtype=torch.float32)


class CollectingOU(OrnsteinUhlenbeckProcessModule):
    """torchrl's OU module, adding its noise whatever the exploration type. It is on the
    collecting policy only (evaluations drive the actor alone), and the exploration type is
    process-wide: a ``DDPGLoss`` forward, which sets it to deterministic while it runs,
    would otherwise switch off the noise of a collection running in another thread."""

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.ou.add_sample(tensordict, self.eps,
                                  is_init=tensordict.get(self.is_init_key, None))


def ou_exploration(action_spec: TensorSpec, annealing_frames: int,
                   mu: float | Sequence[float] = PAPER_OU_MU,
                   sigma: float | Sequence[float] = PAPER_OU_SIGMA, theta: float = 0.15,
                   x0: float | Sequence[float] = 0.0) -> CollectingOU:
    """The paper's exploration noise as a torchrl module to put after the actor.

    Args:
        action_spec: the env's continuous action spec; actions are clamped to it.
        annealing_frames: env frames over which the exploration rate decays from 1 to 0
            (the run's budget); call ``module.step(frames)`` after each collected batch.
        mu, sigma: the OU mean and noise scale, one number or one per action dimension.
        theta: the pull towards mu per step, in (0, 1].
        x0: the process's value at each episode start.
    """
    dims = action_spec.shape[-1]
    if not 0.0 < theta <= 1.0:
        raise ValueError(f"theta must be in (0, 1] (the pull towards mu per step), got {theta!r}")
    if not isinstance(annealing_frames, int) or annealing_frames < 1:
        raise ValueError(f"annealing_frames must be a positive int, got {annealing_frames!r}")
    return CollectingOU(
        spec=action_spec.clone(), eps_init=1.0, eps_end=0.0,
        annealing_num_steps=annealing_frames, theta=theta,
        mu=_per_dimension("mu", mu, dims), sigma=_per_dimension("sigma", sigma, dims, 0.0),
        dt=1.0, x0=_per_dimension("x0", x0, dims))
