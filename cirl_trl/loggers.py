"""The run's logger, one override away: ``logger=csv`` (the default, no account or server),
``tensorboard``, ``wandb`` or ``mlflow``, each torchrl's own (``torchrl.record.loggers``).

The csv, tensorboard and wandb nodes are torchrl's (``torchrl.trainers.algorithms.configs``);
``conf/logger/mlflow.yaml`` is this project's. Every backend writes inside the run directory
unless its config says otherwise: ``logs/`` (csv, tensorboard, wandb) or ``mlruns/`` (an
MLflow file store). Metric names are grouped ``train/``, ``eval/``, ``time/`` and
``reward/<term>``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import Logger
from torchrl.record.loggers.csv import CSVLogger

from cirl_trl.errors import ConfigError

PACKAGES = {"TensorboardLogger": "tensorboard", "wandb": "wandb", "MLFlowLogger": "mlflow-skinny"}
"""The pip package each backend needs, by a part of its ``_target_``."""


def make_logger(logger_cfg: Mapping[str, Any] | DictConfig | None, run_dir: str | Path,
                exp_name: str) -> Logger:
    """The logger ``logger_cfg`` describes (None: csv), writing under ``run_dir``."""
    run_dir = Path(run_dir)
    if logger_cfg is None:
        return CSVLogger(exp_name=exp_name, log_dir=str(run_dir / "logs"))
    cfg = OmegaConf.to_container(logger_cfg, resolve=True) if isinstance(
        logger_cfg, DictConfig) else dict(logger_cfg)
    target = str(cfg.get("_target_", ""))
    cfg["exp_name"] = exp_name
    if "MLFlowLogger" in target:
        cfg["tracking_uri"] = cfg.get("tracking_uri") or (run_dir / "mlruns").resolve().as_uri()
        if cfg["tracking_uri"].startswith("file:"):
            # MLflow 3 asks file stores to opt in; a run directory's store needs no server
            os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")
    elif cfg.get("log_dir") in (None, "tb_logs"):  # torchrl's defaults: the working directory
        cfg["log_dir"] = str(run_dir / "logs")
    if "wandb" in target and cfg.get("save_dir") is None:
        cfg["save_dir"] = str(run_dir / "logs")
    try:
        return instantiate(cfg)
    except (InstantiationException, ImportError) as err:
        cause = err.__cause__ or err
        if isinstance(cause, ImportError):
            package = next((p for key, p in PACKAGES.items() if key in target), cause.name)
            raise ConfigError(f"logger {target} needs the {package} package: pip install "
                              f"{package} (or pip install -e '.[loggers]')") from None
        raise
