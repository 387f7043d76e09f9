"""CIL's agent rules on an actor's controls, on tensors and driving the real town."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from _conf import option
from _routes import SHORT_STRAIGHT, shortest_poses
from _standing_actor import standing_checkpoint
from hydra.utils import instantiate
from omegaconf import OmegaConf
from tensordict import TensorDict

from cirl_trl.benchmark.policies import load_policy
from cirl_trl.checkpoints import save_checkpoint
from cirl_trl.evaluation.episodes import run_episodes
from cirl_trl.models import CILControl, build_actor, with_control

ROOT = Path(__file__).resolve().parents[1]
SMALL = OmegaConf.to_container(OmegaConf.load(ROOT / "conf/model/cil_small.yaml"))
ENV = OmegaConf.to_container(option("env/town"), resolve=True)


def _controlled(action: list[float], speed_kmh: float, speed_pred_kmh: float) -> list[float]:
    td = TensorDict({"action": torch.tensor([action]), "speed": torch.tensor([[speed_kmh]]),
                     "speed_pred": torch.tensor([[speed_pred_kmh]])}, [1])
    return [round(v, 4) for v in CILControl()(td).get("action")[0].tolist()]


def test_a_faint_brake_or_one_below_the_throttle_is_released():
    assert _controlled([0.1, 0.3, 0.05], 20.0, 20.0) == [0.1, 0.3, 0.0]   # below 0.1
    assert _controlled([0.1, 0.3, 0.2], 20.0, 20.0) == [0.1, 0.3, 0.0]    # below the throttle
    assert _controlled([0.1, 0.2, 0.5], 20.0, 20.0) == [0.1, 0.2, 0.5]    # a real brake


def test_no_throttle_above_the_speed_limit_unless_braking():
    assert _controlled([0.0, 0.6, 0.0], 40.0, 40.0) == [0.0, 0.0, 0.0]
    assert _controlled([0.0, 0.6, 0.0], 30.0, 40.0) == [0.0, 0.6, 0.0]


def test_a_stopped_car_in_a_scene_to_drive_in_gets_throttle_and_no_brake():
    # CIL: throttle += (5.6 m/s - speed) / 25 m/s, where speed < 2 m/s and the head says > 3
    assert _controlled([0.0, 0.05, 0.6], 0.0, 20.0) == [0.0, round(0.05 + 20.16 / 90, 4), 0.0]
    assert _controlled([0.0, 0.05, 0.6], 0.0, 5.0) == [0.0, 0.05, 0.6]   # the head says stay
    assert _controlled([0.0, 0.05, 0.6], 10.0, 20.0) == [0.0, 0.05, 0.6]  # already moving


def test_bad_rules_and_controls_are_refused_by_name():
    with pytest.raises(ValueError, match=r"unknown control rule\(s\) \['brake'\]"):
        CILControl({"brake": 0.1})
    with pytest.raises(ValueError, match=r"control rule speed_limit_kmh must be a number >= 0, "
                                         r"got -1"):
        CILControl({"speed_limit_kmh": -1})
    with pytest.raises(ValueError, match=r"control='pid': choose one of \['cil', 'raw'\]"):
        with_control(torch.nn.Identity(), "pid")


def test_an_actor_that_stands_drives_off_through_the_rules(tmp_path):
    # the bare net stands for the whole episode, CIL's agent pulls away
    path = standing_checkpoint(tmp_path / "best.pt")
    config = ENV["base_env"]["config"]
    episode = {"task": "straight", "pose_index": SHORT_STRAIGHT, "weather": "ClearNoon"}
    transforms = [instantiate(ENV["transforms"][k]) for k in ("image", "crop")]
    speeds = {}
    for control in ("raw", "cil"):
        loaded = load_policy(path, config, transforms, control=control)
        outcome, = run_episodes(loaded.module, config, [episode], loaded.transforms,
                                workers=1, progress=False)
        speeds[control] = outcome["average_speed_kmh"]
    assert speeds["raw"] < 0.1 and speeds["cil"] > 3.0


def test_a_networks_episodes_do_not_depend_on_how_they_fall_into_jobs(tmp_path):
    """The policy acts on every town of its batch each step, the ended ones too: a
    network's outputs for a town change in their last bits with the size of its batch, so
    each town's are those of a batch of the same size in one job or two, in one worker or
    two, with or without the towns refilled (the towns here all of one town model)."""
    loaded = load_policy(standing_checkpoint(tmp_path / "best.pt"), ENV["base_env"]["config"],
                         [instantiate(ENV["transforms"][k]) for k in ("image", "crop")])
    episodes = [{"task": "straight", "pose_index": p, "weather": "ClearNoon"}
                for p in shortest_poses("straight", 4)]
    one_job, two_jobs = (run_episodes(loaded.module, ENV["base_env"]["config"], episodes,
                                      loaded.transforms, envs_per_worker=2, workers=workers,
                                      seed=3, progress=False)
                         for workers in (1, 2))
    assert one_job == two_jobs and all(r["distance_km"] > 0.02 for r in one_job)


def test_the_rl_baselines_from_scratch_drive_raw(tmp_path):
    # their speed heads were never trained, so CIL's rules would act on noise
    net = build_actor(SMALL).eval()
    payload = {"model_config": net.config, "state_dict": net.state_dict()}
    config = ENV["base_env"]["config"]
    for method, ruled in (("il", True), ("cirl", True), ("rl_scratch", False), ("rl_a3c", False)):
        path = save_checkpoint(tmp_path / f"{method}.pt", {**payload, "method": method})
        module = load_policy(path, config).module
        assert any(isinstance(m, CILControl) for m in module.modules()) == ruled, method
