"""Shipped policies: committed checkpoints scored by a short name, checked by their SHA-256."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from _conf import option
from omegaconf import OmegaConf

from cirl_trl.benchmark.policies import load_policy
from cirl_trl.benchmark.shipped import ship_checkpoint, shipped_checkpoint, shipped_manifest
from cirl_trl.benchmark.suite import evaluate
from cirl_trl.checkpoints import save_checkpoint
from cirl_trl.errors import CheckpointError
from cirl_trl.models import build_actor
from cirl_trl.models.checkpoint import load_actor

ROOT = Path(__file__).resolve().parents[1]
SMALL = OmegaConf.to_container(OmegaConf.load(ROOT / "conf/model/cil_small.yaml"))


def _checkpoint(tmp_path: Path) -> tuple[Path, torch.nn.Module]:
    torch.manual_seed(0)
    net = build_actor(SMALL).eval()
    path = save_checkpoint(tmp_path / "best.pt", {"model_config": net.config,
                                                  "state_dict": net.state_dict()})
    return path, net


def test_a_shipped_checkpoint_loads_by_its_name_with_its_provenance(tmp_path):
    source, net = _checkpoint(tmp_path)
    shipped = tmp_path / "shipped"
    entry = ship_checkpoint("il", source, shipped, command="python recipes/train_il.py")
    assert entry["command"] == "python recipes/train_il.py"
    assert entry["bytes"] == source.stat().st_size and len(entry["sha256"]) == 64
    assert shipped_manifest(shipped)["il"] == entry
    loaded, _ = load_actor(shipped_checkpoint("il", shipped))
    image = torch.rand(2, 3, 64, 96)
    speed, command = torch.tensor([[10.0], [0.0]]), torch.tensor([0, 2])
    with torch.no_grad():
        torch.testing.assert_close(loaded.eval()(image, speed, command), net(image, speed, command))


def test_a_damaged_or_unknown_shipped_policy_is_refused_by_name(tmp_path):
    source, _ = _checkpoint(tmp_path)
    shipped = tmp_path / "shipped"
    ship_checkpoint("cirl", source, shipped)
    with pytest.raises(CheckpointError, match=r"no shipped policy 'mp'; shipped: cirl"):
        shipped_checkpoint("mp", shipped)
    data = bytearray((shipped / "cirl.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (shipped / "cirl.pt").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"'cirl': .*cirl\.pt has SHA-256 .* damaged"):
        shipped_checkpoint("cirl", shipped)
    with pytest.raises(ValueError, match=r"name='a b' must be a word"):
        ship_checkpoint("a b", source, shipped)


ENV = OmegaConf.to_container(option("env/town"), resolve=True)


@pytest.mark.parametrize(("name", "camera"), [("il", "top_down"), ("cirl", "top_down"),
                                             ("il_forward", "forward"),
                                             ("cirl_forward", "forward")])
def test_the_committed_policies_load_by_name_and_drive_their_probe_routes(name, camera):
    # what the README quotes them for: each completes the probe's Straight routes (poses 0-1
    # of the training town, ClearNoon) on the camera it learnt from, from a fresh clone,
    # without training
    assert {"il", "cirl", "il_forward", "cirl_forward"} <= set(shipped_manifest())
    config = {**ENV["base_env"]["config"]}
    config["camera"] = {**config["camera"], "kind": camera}
    loaded = load_policy(name, config)
    assert loaded.method == name.removesuffix("_forward")
    results = evaluate(loaded.module, config, ["training"], ["straight"], poses=2,
                       transforms=loaded.transforms, workers=1, weathers=["ClearNoon"],
                       progress=False)
    assert results["training"]["straight"]["success_rate"] == 1.0
