"""Collection on Ray for real: a local 2-CPU Ray cluster, two remote collectors driving
towns through torchrl's RayCollector (skipped where Ray is not installed)."""

from __future__ import annotations

import functools
import time

import pytest
import torch
from _conf import option
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModule

from cirl_trl.errors import ConfigError
from cirl_trl.reinforcement.collectors import make_collector
from cirl_trl.reinforcement.envs import make_worker_env, town_overrides

ENV = OmegaConf.to_container(option("env/town"), resolve=True)
RAY = {**OmegaConf.to_container(OmegaConf.load("conf/collector/ray.yaml")), "cluster_cpus": 2}


def _throttle() -> TensorDictModule:
    """Straight ahead at half throttle, so the cars move and the frames differ; built of
    torch's own modules, which Ray's workers unpickle without this test file."""
    linear = torch.nn.Linear(1, 3)
    with torch.no_grad():
        linear.weight.zero_()
        linear.bias.copy_(torch.tensor([0.0, 0.5, 0.0]))
    return TensorDictModule(linear, in_keys=["speed"], out_keys=["action"])


def _make_env():
    overrides = town_overrides(ENV, 2, ["ClearNoon"], ["straight"], 1)
    return functools.partial(make_worker_env, ENV, overrides, [])


@pytest.mark.slow
def test_two_ray_collectors_drive_towns_give_every_frame_and_follow_the_weights():
    ray = pytest.importorskip("ray")
    policy = _throttle()
    collector = make_collector(RAY, _make_env(), _make_env(), policy, frames_per_batch=40,
                               total_frames=160, device=torch.device("cpu"), seed=0)
    batches = []
    try:
        assert ray.cluster_resources()["CPU"] == 2
        for batch in collector:
            batches.append(batch)
            if len(batches) == 2:  # the learner's new weights reach the remote policies
                with torch.no_grad():
                    policy.module.bias.copy_(torch.tensor([0.0, 0.9, 0.0]))
            collector.update_policy_weights_()
    finally:
        collector.shutdown()
        ray.shutdown()
    assert [b.numel() for b in batches] == [40, 40, 40, 40]
    throttle = [b.get("action")[..., 1].unique().tolist() for b in batches]
    assert throttle[:2] == [[0.5], [0.5]] and throttle[3] == [pytest.approx(0.9)]
    # two collectors x two towns x ten steps, each town its own trajectory
    assert batches[0].shape == (2, 2, 10)
    speeds = torch.cat([b.get(("next", "speed")).reshape(-1) for b in batches])
    assert speeds.max() > 5.0  # km/h: the towns really drove
    assert torch.isfinite(torch.cat([b.get(("next", "reward")).reshape(-1) for b in batches])).all()


def test_an_unreachable_ray_cluster_is_named_in_seconds():
    pytest.importorskip("ray")
    policy = _throttle()
    start = time.monotonic()
    with pytest.raises(ConfigError, match=r"collector.address='127.0.0.1:1': the Ray cluster "
                                          r"cannot be reached"):
        make_collector({**RAY, "address": "127.0.0.1:1"}, _make_env(), _make_env(), policy,
                       40, 120, torch.device("cpu"), 0)
    assert time.monotonic() - start < 30


def test_a_batch_the_collectors_cannot_share_is_refused():
    pytest.importorskip("ray")
    policy = _throttle()
    with pytest.raises(ConfigError, match="num_collectors=3 must divide the 40 frames"):
        make_collector({**RAY, "num_collectors": 3}, _make_env(), _make_env(), policy, 40, 120,
                       torch.device("cpu"), 0)


@pytest.mark.slow
def test_the_rl_stage_trains_through_ray_collectors(tmp_path):
    ray = pytest.importorskip("ray")
    import torchrl.trainers.algorithms.configs  # noqa: F401  torchrl's config nodes
    from hydra import compose, initialize

    from cirl_trl.reinforcement import train_ddpg

    with initialize(config_path="../conf", version_base="1.3"):
        cfg = compose("train_rl", overrides=[
            "env=gymnasium", "env.id=Pendulum-v1", "model=mlp", "init=scratch",
            "rl.workers=1", "rl.steps_per_batch=50", "rl.updates_per_frame=1",
            "rl.replay_buffer.batch_size=64", "rl.critic_warmup_frames=0",
            "rl.warmup_frames=100", "rl.total_frames=400", "rl.eval.every_frames=400",
            "rl.eval.episodes=1", "collector=ray", "collector.num_collectors=2"])
    try:
        summary = train_ddpg(cfg, tmp_path, progress=False)
    finally:
        ray.shutdown()
    assert summary["frames"] == 400 and summary["updates"] == 300
    assert summary["history"][-1]["frames"] == 400
