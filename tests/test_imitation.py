"""The imitation stage for real: a tiny data set, a few optimiser steps, files on disk."""

from __future__ import annotations

import copy
import logging

import numpy as np
import pytest
import torch
from _conf import option
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cirl_trl.checkpoints import save_checkpoint
from cirl_trl.data import load_demos
from cirl_trl.data.collect import collect_demos
from cirl_trl.envs.town_env import camera_view
from cirl_trl.errors import CheckpointError, DatasetError
from cirl_trl.imitation import train_imitation
from cirl_trl.imitation.train import _preprocess, batch_sampler
from cirl_trl.models import build_actor
from cirl_trl.models.checkpoint import load_actor

IL = OmegaConf.to_container(option("il/default"))
SMALL = OmegaConf.to_container(OmegaConf.load("conf/model/cil_small.yaml"))
PAPER = OmegaConf.to_container(OmegaConf.load("conf/model/cil_paper.yaml"))
ENV = option("env/town")


def _transforms() -> dict:
    return {k: instantiate(ENV.transforms[k]) for k in ("image", "crop")}


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "d"
    collect_demos(path, 400, {"town": "town1"}, [{"task": "navigation"},
                                                {"task": "navigation_dynamic"}],
                  {"fraction": 0.15}, workers=1, envs_per_worker=2, steps_per_batch=50,
                  progress=False)
    return path


def _il(**changes) -> dict:
    il = copy.deepcopy(IL)
    il.update(steps=20, batch_size=16, eval_every_steps=10, log_every_steps=5,
              max_validation_frames=64, validation_fraction=0.3)
    il.update(changes)
    return il


def test_a_small_data_set_can_be_overfit(demos, tmp_path):
    frames, _ = load_demos(demos)
    index = torch.arange(64)
    il = _il(steps=150, batch_size=64, lr=2e-3, validation_fraction=0.0, exclude_perturbed=False,
             lr_decay_steps=10_000, eval_every_steps=150, ema_decay=None)
    il["augment"]["enabled"] = False
    model = {**SMALL, "fc_dropout": 0.0}
    # the same 64 frames every step: a data set of 64 frames
    small = frames[index].clone()
    small_path = tmp_path / "small"
    from cirl_trl.data import DemoWriter

    writer = DemoWriter(small_path, 64)
    writer.append(small)
    summary, net = train_imitation(small_path, tmp_path / "run", model, _transforms(), il,
                                   progress=False)
    batch = _preprocess(load_demos(small_path)[0], index, torch.nn.Sequential(
        *_transforms().values()))
    with torch.no_grad():
        action, _ = net(batch["image"], batch["speed"], batch["command"])
    error = (action - batch["expert_action"]).pow(2).mean()
    baseline = (batch["expert_action"] - batch["expert_action"].mean(0)).pow(2).mean()
    assert error < 0.2 * baseline, (float(error), float(baseline))
    assert summary["steps"] == 150


def test_the_checkpoint_records_the_camera_its_data_was_seen_through(demos, tmp_path):
    camera = OmegaConf.to_container(ENV.base_env.config.camera)
    train_imitation(demos, tmp_path / "run", SMALL, _transforms(), _il(steps=10),
                    progress=False, camera=camera)
    _, payload = load_actor(tmp_path / "run" / "checkpoints" / "best.pt", SMALL)
    assert payload["camera"] == camera_view(camera) and payload["camera"]["kind"] == "top_down"
    # the data set holds top-down frames: another camera's run is refused before it trains
    with pytest.raises(DatasetError, match="80 x 96, the env's forward camera gives 88 x 200"):
        train_imitation(demos, tmp_path / "forward", SMALL, _transforms(), _il(steps=10),
                        progress=False, camera={**camera, "kind": "forward"})
    assert not (tmp_path / "forward" / "checkpoints").exists()


def test_checkpoint_reloads_into_an_identical_policy(demos, tmp_path):
    _, net = train_imitation(demos, tmp_path / "run", SMALL, _transforms(), _il(),
                             progress=False)
    loaded, payload = load_actor(tmp_path / "run" / "checkpoints" / "last.pt", SMALL)
    frames, _ = load_demos(demos)
    batch = _preprocess(frames, torch.arange(8), torch.nn.Sequential(*_transforms().values()))
    with torch.no_grad():
        a = net(batch["image"], batch["speed"], batch["command"])
        b = loaded(batch["image"], batch["speed"], batch["command"])
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert payload["step"] == 20 and payload["preprocess"]["crop"]["height"] == 64
    assert (tmp_path / "run" / "checkpoints" / "best.pt").exists()
    assert list((tmp_path / "run" / "logs").rglob("loss.csv"))


def test_a_rerun_resumes_from_the_last_checkpoint(demos, tmp_path):
    first, _ = train_imitation(demos, tmp_path / "run", SMALL, _transforms(), _il(steps=10),
                               progress=False)
    second, _ = train_imitation(demos, tmp_path / "run", SMALL, _transforms(), _il(steps=30),
                                progress=False)
    assert first["steps"] == 10 and second["steps"] == 30 and second["steps_this_run"] == 20


def test_a_moving_average_of_the_weights_is_what_is_kept_and_resumed(demos, tmp_path):
    run = tmp_path / "run"
    _, net = train_imitation(demos, run, SMALL, _transforms(), _il(steps=10, ema_decay=0.9),
                             progress=False)
    last = torch.load(run / "checkpoints" / "last.pt", weights_only=False)
    kept, trained = last["state_dict"], last["trained_state_dict"]
    assert all(torch.equal(kept[k], v) for k, v in net.state_dict().items())
    assert not all(torch.equal(kept[k], trained[k]) for k in kept)
    # decay 0: the average is the last step's weights
    train_imitation(demos, tmp_path / "zero", SMALL, _transforms(), _il(steps=10, ema_decay=0.0),
                    progress=False)
    zero = torch.load(tmp_path / "zero" / "checkpoints" / "last.pt", weights_only=False)
    assert all(torch.equal(zero["state_dict"][k], zero["trained_state_dict"][k])
               for k in zero["state_dict"])
    second, _ = train_imitation(demos, run, SMALL, _transforms(), _il(steps=20, ema_decay=0.9),
                                progress=False)
    assert second["steps"] == 20 and second["steps_this_run"] == 10
    before = (run / "checkpoints" / "last.pt").read_bytes()
    with pytest.raises(CheckpointError, match=r"an average of the weights, so it cannot resume "
                                              r"with il\.ema_decay=None"):
        train_imitation(demos, run, SMALL, _transforms(), _il(steps=30, ema_decay=None),
                        progress=False)
    assert (run / "checkpoints" / "last.pt").read_bytes() == before


def test_the_job_log_tells_the_start_each_checkpoint_the_resume_and_the_end(demos, tmp_path,
                                                                           caplog):
    caplog.set_level(logging.INFO, logger="cirl_trl")
    run = tmp_path / "run"
    train_imitation(demos, run, SMALL, _transforms(), _il(steps=10), progress=False)
    train_imitation(demos, run, SMALL, _transforms(), _il(steps=20), progress=False)
    lines = [r.getMessage() for r in caplog.records if r.name == "cirl_trl.imitation.train"]
    assert len(lines) == 7, lines
    assert lines[0].startswith(f"imitation in {run}: 10 steps of batch 16, device=cpu; {demos}: ")
    assert lines[1].startswith("step 10 of 10: validation loss ")
    assert lines[1].endswith(f"the best so far (best.pt); checkpoint {run}/checkpoints/last.pt")
    assert lines[2].startswith("imitation finished at step 10 (10 this run, ")
    assert lines[3].startswith(f"imitation in {run}: 20 steps")
    assert lines[4].startswith(f"resumed from {run}/checkpoints/last.pt at step 10 (best ")
    assert lines[5].startswith("step 20 of 20: validation loss ")
    assert lines[6].startswith("imitation finished at step 20 (10 this run, ")
    assert lines[6].endswith(f"in {run}/checkpoints/best.pt")


def test_training_seeds_share_the_validation_episodes_of_one_split_seed(demos, tmp_path):
    held_out = [train_imitation(demos, tmp_path / f"seed{seed}", SMALL, _transforms(),
                                _il(steps=1, seed=seed), progress=False)[0]["validation_episodes"]
                for seed in (0, 1)]
    assert held_out[0] and held_out[0] == held_out[1]


def test_image_size_the_model_cannot_take_is_refused_by_file(demos, tmp_path):
    with pytest.raises(DatasetError, match=str(demos)) as err:
        train_imitation(demos, tmp_path / "run", PAPER, _transforms(), _il(), progress=False)
    assert "88, 200" in str(err.value) and not (tmp_path / "run" / "checkpoints").exists()


def test_missing_data_set_is_refused(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        train_imitation(tmp_path / "nowhere", tmp_path / "run", SMALL, _transforms(), _il(),
                        progress=False)


def test_checkpoint_of_another_architecture_is_refused(demos, tmp_path):
    train_imitation(demos, tmp_path / "run", SMALL, _transforms(), _il(steps=10),
                    progress=False)
    last = tmp_path / "run" / "checkpoints" / "last.pt"
    other = {**SMALL, "joint_fc": [128]}
    before = last.read_bytes()
    with pytest.raises(CheckpointError, match="joint_fc"):
        load_actor(last, other)
    with pytest.raises(CheckpointError, match="joint_fc"):  # resuming into another model
        train_imitation(demos, tmp_path / "run", other, _transforms(), _il(steps=20),
                        progress=False)
    assert last.read_bytes() == before  # nothing on disk was overwritten


def test_a_checkpoint_from_before_the_initial_brake_setting_loads_into_todays_model(tmp_path):
    # the shipped il.pt has no initial_brake_bias; it sets fresh weights, not the architecture
    net = build_actor(SMALL)
    config = {k: v for k, v in net.config.items() if k != "initial_brake_bias"}
    path = save_checkpoint(tmp_path / "old.pt", {"model_config": config,
                                                 "state_dict": net.state_dict()})
    for bias in (-3.0, 0.0):
        loaded, _ = load_actor(path, {**SMALL, "initial_brake_bias": bias})
        torch.testing.assert_close(loaded.branches[0][-1].bias, net.branches[0][-1].bias)


def test_damaged_checkpoint_is_refused(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"bad\.pt"):
        load_actor(bad)


def test_command_sampling_draws_each_command_equally_often():
    commands = torch.tensor([0] * 900 + [1] * 10 + [2] * 60 + [3] * 30)
    draw = batch_sampler(commands, "command")
    index = draw(np.random.default_rng(0), 40000)
    counts = torch.bincount(commands[index], minlength=4).double() / len(index)
    assert torch.allclose(counts, torch.full((4,), 0.25, dtype=torch.double), atol=0.01)
    uniform = batch_sampler(commands, "uniform")(np.random.default_rng(0), 40000)
    assert abs(float((commands[uniform] == 0).double().mean()) - 0.9) < 0.01


def test_command_sampling_skips_commands_without_frames_and_refuses_unknown_modes():
    commands = torch.tensor([0] * 50 + [3] * 50)
    index = batch_sampler(commands, "command")(np.random.default_rng(1), 1000)
    assert set(commands[index].tolist()) == {0, 3}
    with pytest.raises(ValueError, match=r"il.sampling='steer': must be one of uniform, command"):
        batch_sampler(commands, "steer")


def test_brake_share_sets_how_much_of_each_commands_draws_is_braking():
    commands = torch.tensor([0] * 900 + [2] * 100)
    braking = torch.zeros(1000, dtype=torch.bool)
    braking[:45] = True  # 5 % of Follow's frames
    braking[900:902] = True  # 2 % of TurnLeft's
    index = batch_sampler(commands, "command", braking, 0.25)(np.random.default_rng(0), 40000)
    for command in (0, 2):
        drawn = index[commands[index] == command]
        assert len(drawn) == pytest.approx(20000, rel=0.03)
        assert float(braking[drawn].double().mean()) == pytest.approx(0.25, abs=0.01)
    as_they_come = batch_sampler(commands, "uniform")(np.random.default_rng(0), 40000)
    assert float(braking[as_they_come].double().mean()) == pytest.approx(0.047, abs=0.005)
    # a command with no braking frames draws from the others alone
    never = batch_sampler(commands, "command", torch.zeros(1000, dtype=torch.bool), 0.5)
    assert len(never(np.random.default_rng(1), 100)) == 100


def test_the_training_step_in_bfloat16_keeps_float32_weights_and_learns(demos, tmp_path):
    il = _il(steps=30, precision="bfloat16", ema_decay=None)
    summary, net = train_imitation(demos, tmp_path / "bf16", SMALL, _transforms(), il,
                                   progress=False)
    reference, _ = train_imitation(demos, tmp_path / "fp32", SMALL, _transforms(),
                                   _il(steps=30, ema_decay=None), progress=False)
    assert all(p.dtype == torch.float32 for p in net.parameters())
    assert summary["skipped_batches"] == 0
    # the same draws, rounded otherwise: near float32's loss, not equal to it
    assert summary["best_val_loss"] != reference["best_val_loss"]
    assert abs(summary["best_val_loss"] - reference["best_val_loss"]) < 0.25 * reference[
        "best_val_loss"]
