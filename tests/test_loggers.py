"""The logger backends that need no account, for real: csv, tensorboard, mlflow (a local
file store), each through its Hydra node, writing what the stages log."""

from __future__ import annotations

import pytest
import torchrl.trainers.algorithms.configs  # noqa: F401  registers torchrl's config nodes
from _routes import SHORT_STRAIGHT
from hydra import compose, initialize

from cirl_trl.errors import ConfigError
from cirl_trl.loggers import make_logger


def _logger_cfg(name: str):
    with initialize(config_path="../conf", version_base="1.3"):
        return compose("train_rl", overrides=[f"logger={name}"]).logger


def _log_some(logger) -> None:
    for step in (10, 20):
        logger.log_scalar("train/loss_critic", 1.0 / step, step=step)
        logger.log_scalar("reward/steer", -0.1, step=step)
        logger.log_scalar("time/collect_s", 0.5 * step, step=step)
    logger.log_scalar("eval/success_rate", 0.25, step=20)


def test_csv_writes_one_file_per_metric(tmp_path):
    logger = make_logger(_logger_cfg("csv"), tmp_path, "ddpg")
    _log_some(logger)
    scalars = tmp_path / "logs" / "ddpg" / "scalars"
    rows = (scalars / "train" / "loss_critic.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows] == ["10", "20"]
    for name in ("reward/steer.csv", "time/collect_s.csv", "eval/success_rate.csv"):
        assert (scalars / name).is_file(), name


def test_tensorboard_writes_events_that_read_back(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logger = make_logger(_logger_cfg("tensorboard"), tmp_path, "ddpg")
    _log_some(logger)
    logger.experiment.flush()
    events = EventAccumulator(str(tmp_path / "logs" / "ddpg")).Reload()
    assert {"train/loss_critic", "reward/steer", "time/collect_s",
            "eval/success_rate"} <= set(events.Tags()["scalars"])
    assert [e.step for e in events.Scalars("train/loss_critic")] == [10, 20]


def test_mlflow_writes_a_local_file_store(tmp_path):
    mlflow = pytest.importorskip("mlflow")
    logger = make_logger(_logger_cfg("mlflow"), tmp_path, "ddpg")
    _log_some(logger)
    client = mlflow.tracking.MlflowClient(tracking_uri=(tmp_path / "mlruns").as_uri())
    (run,) = client.search_runs([logger.id])  # the logger's id is its experiment's
    run_id = run.info.run_id
    history = client.get_metric_history(run_id, "train/loss_critic")
    assert [(m.step, m.value) for m in history] == [(10, 0.1), (20, 0.05)]
    assert client.get_metric_history(run_id, "eval/success_rate")[0].value == 0.25
    mlflow.end_run()


def test_a_missing_backend_package_is_named(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_mlflow(name, *args, **kwargs):
        if name == "mlflow" or name.startswith("mlflow."):
            raise ModuleNotFoundError("No module named 'mlflow'", name="mlflow")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_mlflow)
    with pytest.raises(ConfigError, match="needs the mlflow-skinny package: pip install"):
        make_logger(_logger_cfg("mlflow"), tmp_path, "ddpg")


def test_an_unknown_logger_lists_the_valid_ones():
    with pytest.raises(Exception, match=r"(?s)Could not find 'logger/sqlite'.*csv.*mlflow"):
        _logger_cfg("sqlite")


def test_evaluation_videos_go_through_the_video_recorder_to_the_logger(tmp_path):
    import torch

    from cirl_trl.reinforcement import train_ddpg

    with initialize(config_path="../conf", version_base="1.3"):
        cfg = compose("train_rl", overrides=[
            "init=scratch", "rl.total_frames=40", "rl.warmup_frames=20", "rl.workers=1",
            "rl.envs_per_worker=2", "rl.steps_per_batch=20", "rl.replay_buffer.batch_size=16",
            "rl.critic_warmup_frames=0", "rl.eval.every_frames=40",
            f"rl.eval.poses=[{SHORT_STRAIGHT}]",
            "rl.eval.tasks=[straight]", "rl.eval.video=true", "rl.eval.video_frame_every=10",
            "rl.checkpoint_replay=false"])
    train_ddpg(cfg, tmp_path, progress=False)
    (video,) = (tmp_path / "logs" / "ddpg" / "videos").rglob("*.pt")
    frames = torch.load(video, weights_only=True)
    assert frames.dim() == 5 and frames.shape[0] == 1 and frames.shape[2] == 3  # N T C H W
    assert frames.shape[-2:] == (80, 96) and frames.shape[1] > 5  # the camera, many frames
