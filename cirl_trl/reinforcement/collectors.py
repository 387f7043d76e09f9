"""Where the RL stage's experience comes from: ``collector=local`` (torchrl's ``Collector``
over a ``ParallelEnv`` of env workers on this machine) or ``collector=ray`` (torchrl's
``RayCollector``: remote collectors on a Ray cluster, local or joined, each with its own
training env and a copy of the policy whose weights follow the learner's)."""

from __future__ import annotations

import functools
import socket
from collections.abc import Callable, Mapping
from typing import Any

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from cirl_trl.errors import ConfigError

BACKENDS = ("local", "ray")


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail in seconds on a cluster address nothing answers at (``ray.init`` waits for
    minutes)."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except (OSError, ValueError) as err:
        raise ConfigError(f"collector.address={address!r}: the Ray cluster cannot be reached "
                          f"({err}); valid: null (a local cluster), auto, host:port or "
                          "ray://host:port") from None


def make_collector(collector_cfg: Mapping[str, Any], make_env: Callable[[int], EnvBase],
                   env: Callable[[], EnvBase], policy: TensorDictModuleBase,
                   frames_per_batch: int, total_frames: int, device: torch.device,
                   seed: int) -> Any:
    """A torchrl collector of ``frames_per_batch`` frames a batch, ``total_frames`` in all,
    its envs seeded from ``seed``; call ``update_policy_weights_()`` after each batch.

    ``make_env(i)`` builds remote collector ``i``'s env where it runs (it must pickle, for
    Ray);
    ``env`` builds the local collector's (a ``ParallelEnv`` of workers, say).
    """
    backend = collector_cfg.get("backend", "local")
    if backend == "local":
        # seeded before the collector's first reset, so the first episodes are seeded too
        # (seeded after it, they were not, and no two runs of one seed drove alike)
        built = env()
        built.set_seed(seed)
        return Collector(built, policy, policy_device=device, env_device="cpu",
                         storing_device="cpu", frames_per_batch=frames_per_batch,
                         total_frames=total_frames)
    if backend != "ray":
        raise ConfigError(f"collector.backend={backend!r}: must be one of {', '.join(BACKENDS)}")
    try:
        import ray
        from torchrl.collectors.distributed import RayCollector
    except ImportError:
        raise ConfigError("collector=ray needs Ray: pip install ray "
                          "(or pip install -e '.[ray]')") from None
    n = collector_cfg["num_collectors"]
    if frames_per_batch % n:
        raise ConfigError(f"collector.num_collectors={n} must divide the {frames_per_batch} "
                          "frames of a batch (rl.workers x rl.envs_per_worker x "
                          "rl.steps_per_batch)")
    address = collector_cfg.get("address")
    if address and address != "auto":
        _check_reachable(address)
    init = {"address": address} if address else {"num_cpus": collector_cfg["cluster_cpus"]}
    if not ray.is_initialized():
        try:
            ray.init(**init, include_dashboard=False, log_to_driver=False,
                     ignore_reinit_error=True)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise ConfigError(f"collector.address={address!r}: the Ray cluster cannot be "
                              f"reached ({str(err).splitlines()[0]})") from None
    remote = {"num_cpus": collector_cfg["num_cpus"], "num_gpus": collector_cfg["num_gpus"]}
    if collector_cfg.get("memory_gb"):
        remote["memory"] = int(collector_cfg["memory_gb"] * 1024**3)
    # the learner sends its weights after each batch (update_policy_weights_); torchrl sets
    # the weight sync up with the first batch, so nothing is sent before it
    makers = [functools.partial(make_env, i) for i in range(n)]
    collector = RayCollector(makers, policy, frames_per_batch=frames_per_batch,
                             total_frames=total_frames, num_collectors=n,
                             remote_configs=remote, sync=True, collector_class=Collector)
    collector.set_seed(seed)
    return collector
