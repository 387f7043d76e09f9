"""Reliability for real: bad config values, damaged and unsafe files, a full disk, NaNs,
kills, simulator fuzzing and determinism, on the real env, recipes and files."""

from __future__ import annotations

import json
import os
import pickle
import re
import resource
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
import torchrl.trainers.algorithms.configs  # noqa: F401  registers torchrl's config nodes
from _conf import option
from _kill import kill_when
from hydra import compose, initialize
from hydra.utils import instantiate
from omegaconf import OmegaConf
from tensordict import TensorDict

from cirl_trl.benchmark import evaluate
from cirl_trl.checkpoints import read_checkpoint, save_checkpoint
from cirl_trl.config import RECIPE_CHECKS, check_config
from cirl_trl.data.collect import collect_demos
from cirl_trl.data.demos import MANIFEST, DemoWriter, load_demos
from cirl_trl.envs.fuzz import DRIVERS, check_step, fuzz
from cirl_trl.envs.town_env import TownEnv
from cirl_trl.errors import CheckpointError, ConfigError, DatasetError, NumericalError
from cirl_trl.guards import MAX_SKIPS_IN_A_ROW, FiniteActions
from cirl_trl.imitation import train_imitation
from cirl_trl.models import build_actor, make_actor
from cirl_trl.reinforcement import train_ddpg

ROOT = Path(__file__).resolve().parents[1]
IL = OmegaConf.to_container(option("il/default"))
SMALL = OmegaConf.to_container(OmegaConf.load(ROOT / "conf/model/cil_small.yaml"))
ENV = option("env/town")
PENDULUM = ("env=gymnasium", "env.id=Pendulum-v1", "model=mlp", "init=scratch", "rl.workers=1",
            "rl.steps_per_batch=50", "rl.updates_per_frame=1", "rl.replay_buffer.batch_size=64",
            "rl.critic_warmup_frames=0", "rl.warmup_frames=100", "rl.total_frames=400",
            "rl.eval.every_frames=400", "rl.eval.episodes=1")


GIVEN = {"train_rl": ("il_checkpoint=best.pt",), "ablations": ("il_checkpoint=best.pt",)}
"""The keys a user must give a recipe (its shipped config leaves them null); the checks do
not open the file."""


def _compose(recipe: str, *overrides: str):
    with initialize(config_path="../conf", version_base="1.3"):
        return compose(recipe, overrides=[*GIVEN.get(recipe, ()), *overrides])


# --- 1. config values -----------------------------------------------------------------------

BAD_VALUES = [
    ("train_rl", "rl.total_frames=-5", r"rl\.total_frames=-5: must be >= 1"),
    ("train_rl", "rl.total_frames=abc", r"rl\.total_frames='abc': .*Integer"),
    ("train_rl", "rl.workers=1.5", r"rl\.workers=1\.5: .*Integer"),
    ("train_rl", "rl.loss.gamma=1.0", r"rl\.loss\.gamma=1\.0: must be in \[0\.0, 1\.0\)"),
    ("train_rl", "rl.loss.gamma=-0.1", r"rl\.loss\.gamma=-0\.1"),
    ("train_rl", "rl.target_net_updater.tau=0", r"tau=0\.0: must be in \(0, 1\]"),
    ("train_rl", "rl.actor_optimizer.lr=-1e-3", r"rl\.actor_optimizer\.lr=-0\.001: must be > 0"),
    ("train_rl", "rl.encoder=half", r"rl\.encoder='half': must be one of frozen, finetune"),
    ("train_rl", "rl.control=pid", r"rl\.control='pid': must be one of cil, raw"),
    ("train_rl", "rl.anchor_action_weights=[1,0]",
     r"rl\.anchor_action_weights=\[1\.0, 0\.0\]: must be 3 numbers >= 0 \(steer, throttle, "
     r"brake\)"),
    ("train_rl", "rl.lr_decay=cosine", r"rl\.lr_decay='cosine': must be one of linear, none"),
    ("train_rl", "rl.nonfinite=ignore", r"rl\.nonfinite='ignore': must be one of stop, skip"),
    ("train_rl", "rl.eval.poses=[3,25]", r"rl\.eval\.poses=\[3, 25\]: .*in \[0, 24\]"),
    ("train_rl", "rl.eval.weather=Fog", r"rl\.eval\.weather='Fog': must be one of ClearNoon"),
    ("train_rl", "init=pretrained", r"init='pretrained': must be one of il, scratch"),
    ("train_rl", "tasks=[parking]", r"tasks=\['parking'\]: must be a non-empty list of straight"),
    ("train_rl", "weathers=[]", r"weathers=\[\]: must be a non-empty list"),
    ("train_rl", "env.base_env.config.town=town3", r"config\.town='town3': must be one of town1"),
    ("train_rl", "env.base_env.config.task=parking", r"config\.task='parking'"),
    ("train_rl", "env.base_env.config.weather=Snow", r"config\.weather='Snow'"),
    ("train_rl", "env.base_env.config.pose_index=25", r"pose_index=25: must be null or in \[0"),
    ("train_rl", "env.base_env.config.camera.height_px=4", r"camera\.height_px=4: must be >= 8"),
    ("train_il", "il.steps=0", r"il\.steps=0: must be >= 1"),
    ("train_il", "il.validation_fraction=1.0", r"il\.validation_fraction=1\.0"),
    ("train_il", "il.lr_decay_factor=2", r"il\.lr_decay_factor=2\.0: must be in \(0, 1\]"),
    ("train_il", "il.augment.probability=1.5", r"il\.augment\.probability=1\.5"),
    ("train_il", "num_threads=0", r"num_threads=0: must be >= 1"),
    ("train_il", "device=tpu", r"device='tpu': must be auto, cpu, cuda or cuda:<index>"),
    ("train_il", "model.image_shape=[3,88,200]", r"model\.image_shape=\[3, 88, 200\]: the "
     r"env's crop gives images of \[3, 64, 96\]"),
    ("train_il", "model.conv=[[16,5,3],[32,3,2],[64,3,2],[64,3,1],[64,3,1],[64,3,1]]",
     r"model: image_shape .* is too small for the conv stack"),
    ("train_il", "env.transforms.crop.height=90", r"crop rows 0:90.*do not fit the camera's 80"),
    ("train_il", "env.transforms.crop.top=-1", r"crop\.top=-1: must be >= 0"),
    ("evaluate", "conditions=[mars]", r"conditions=\['mars'\]: must be a non-empty list of "
     r"training"),
    ("evaluate", "tasks=[]", r"tasks=\[\]: must be a non-empty list"),
    ("evaluate", "poses=26", r"poses=26: must be in \[1, 25\]"),
    ("evaluate", "weathers=[Foggy]", r"weathers=\['Foggy'\]: must be null or"),
    ("evaluate", "workers=0", r"workers=0: must be >= 1"),
    ("evaluate", "control=pid", r"control='pid': must be one of cil, raw"),
    ("evaluate", "weathers_per_condition=0", r"weathers_per_condition=0: must be null or >= 1"),
    ("evaluate", "videos.frame_every=0", r"videos\.frame_every=0: must be in \[1, 6553\]"),
    ("evaluate", "videos.frame_every=10000", r"videos\.frame_every=10000: must be in "),
    ("collect_demos", "data.frames=-1", r"data\.frames=-1: must be null or >= 1"),
    ("collect_demos", "town=town9", r"town='town9': must be one of town1, town2"),
    ("collect_demos", "perturbation.fraction=1", r"perturbation\.fraction=1\.0"),
    ("collect_demos", "collection.envs_per_worker=0", r"envs_per_worker=0: must be >= 1"),
    ("collect_demos", "perturbation.duration_s=[2,1]",
     r"duration_s=\[2\.0, 1\.0\]: must be a \[min, max\] pair of numbers > 0\.0 with min <= max"),
    ("collect_demos", "stops.every_s=-1", r"stops\.every_s=-1\.0: must be >= 0"),
    ("collect_demos", "stops.hold_s=[0,1]", r"stops\.hold_s=\[0\.0, 1\.0\]: must be a \["),
    ("collect_demos", "tasks=[straight,one_turn,navigation]",
     r"collection\.envs_per_worker=4: 3 tasks x 4 weathers need 12 towns, .* must be >= 6"),
    ("fuzz_env", "steps=0", r"steps=0: must be >= 1"),
    ("fuzz_env", "weathers=[Hail]", r"weathers=\['Hail'\]"),
]


@pytest.mark.parametrize("recipe, override, message", BAD_VALUES,
                         ids=[f"{r}:{o}" for r, o, _ in BAD_VALUES])
def test_a_bad_value_is_named_with_what_is_allowed(recipe, override, message):
    with pytest.raises(ConfigError, match=message):
        check_config(_compose(recipe, override), recipe)


@pytest.mark.parametrize("recipe", RECIPE_CHECKS)
def test_the_shipped_configs_pass(recipe, tmp_path):
    (tmp_path / "eval.json").write_text("{}")  # a finished RL run, for plot_rl_curves
    required = {"plot_rl_curves": [f"runs={{cirl: {tmp_path}}}"], "draw_pose_pairs": ["town=town2"]}
    check_config(_compose(recipe, *required.get(recipe, [])), recipe)


RECIPES = sorted(p.stem for p in (ROOT / "recipes").glob("*.py"))

WRONG_VALUES = {  # recipe: (arguments, the start of its one line after "<recipe>: ")
    "ablations": [
        ((), "il_checkpoint=None: must be the imitation checkpoint every ablation starts"),
        (("names=[fast]",), "names=['fast']: must be a non-empty list of none, steer_reward_off"),
        (("il_checkpoint=best.pt", "train_rl=[rl.total_frames]"),
         "train_rl=['rl.total_frames']: must be a list of Hydra overrides (key=value)")],
    "bench_env": [(("camera.height_px=4",), "camera.height_px=4: must be >= 8"),
                  (("num_envs=0",), "num_envs=0: must be >= 1")],
    "bench_rl": [(("updates=0",), "updates=0: must be >= 1"),
                 (("train_rl=['rl.encoder=finetune']",), "rl.encoder='finetune': the bench "
                  "measures the frozen encoder's update")],
    "collect_demos": [(("collection.workers=0",), "collection.workers=0: must be >= 1"),
                      (("weathers=[Fog]",), "weathers=['Fog']: must be a non-empty list of ")],
    "draw_pose_pairs": [((), "town=None: must be one of town1, town2"),
                        (("town=town1",), "town='town1' has its pairs already (the benchmark "
                         "of town1): pass replace=true to draw them again")],
    "drive": [(("driver=human",), "driver='human': must be one of autopilot, random"),
              (("frame_every=0",), "frame_every=0: must be in [1, 6553]")],
    "evaluate": [(("poses=0",), "poses=0: must be in [1, 25]"),
                 (("nocrash=maybe",), "nocrash='maybe': Value 'maybe' is not a valid bool")],
    "fuzz_env": [(("towns=[town3]",), "towns=['town3']: must be a non-empty list of town1"),
                 (("chunk_steps=0",), "chunk_steps=0: must be >= 1")],
    "pipeline": [(("preset.train_il=[il.steps]",),
                  "preset.train_il=['il.steps']: must be a list of Hydra overrides (key=value)"),
                 (("preset=quick", "preset.extras=[videos]"),
                  "preset.extras=['videos']: must be null or a list of Hydra overrides")],
    "plot_rl_curves": [((), "runs=None: must be {label: run directory, ...} of finished RL"),
                       (("runs={cirl: /nowhere}",), "runs={'cirl': '/nowhere'}: must be ")],
    "render_sheets": [(("weather_view.town=town3",),
                       "weather_view.town='town3': must be one of town1, town2"),
                      (("warmup_steps=-1",), "warmup_steps=-1: must be >= 0")],
    "train_a2c": [(("a2c.lr_decay=cosine",), "a2c.lr_decay='cosine': must be one of linear"),
                  (("a2c.loss.critic_coeff=0",), "a2c.loss.critic_coeff=0.0: must be > 0.0")],
    "train_il": [(("il.sampling=random",), "il.sampling='random': must be one of uniform"),
                 (("il.batch_size=0",), "il.batch_size=0: must be >= 1"),
                 (("data_path=/nowhere/demos",), "data set /nowhere/demos does not exist")],
    "train_perception": [(("every_k=0",), "every_k=0: must be >= 1"),
                         (("class_weight_power=3",),
                          "class_weight_power=3.0: must be in [0.0, 2.0]")],
    "train_rl": [((), "il_checkpoint=None: init=il needs an imitation checkpoint"),
                 (("rl.exploration.sigma=-1",), "rl.exploration.sigma=-1: must be a number or "
                  "a list of numbers (one per action dimension), each >= 0"),
                 (("rl.loss.gamma=2",), "rl.loss.gamma=2.0: must be in [0.0, 1.0)")],
}
WALK = [(r, args, message) for r in RECIPES for args, message in WRONG_VALUES.get(r, [])]


def test_every_recipe_is_checked_and_walked_with_wrong_values():
    """A new recipe in recipes/ fails here until it is checked and given wrong values."""
    assert sorted(RECIPE_CHECKS) == RECIPES
    assert sorted(WRONG_VALUES) == RECIPES
    assert all(len(cases) >= 2 for cases in WRONG_VALUES.values())


@pytest.fixture(scope="module")
def walked(tmp_path_factory) -> list[dict]:
    """Every case of the walk run as its recipe's command line, all in one process
    (``tests/_walk.py``: 30 recipe processes cost six minutes of imports)."""
    tmp = tmp_path_factory.mktemp("walk")
    cases = [(r, [*a, f"hydra.run.dir={tmp / str(k)}"]) for k, (r, a, _) in enumerate(WALK)]
    (tmp / "cases.json").write_text(json.dumps(cases))
    result = subprocess.run([sys.executable, "tests/_walk.py", str(tmp / "cases.json"),
                             str(tmp / "results.json")], cwd=ROOT, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads((tmp / "results.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("case", range(len(WALK)),
                         ids=[f"{r}:{' '.join(a) or 'bare'}" for r, a, _ in WALK])
def test_a_wrong_value_is_one_line_without_a_traceback(walked, case):
    recipe, _, message = WALK[case]
    result = walked[case]
    lines = (result["stdout"] + result["stderr"]).strip().splitlines()
    assert result["status"] != 0
    assert "Traceback" not in result["stderr"], result["stderr"][-3000:]
    assert len(lines) == 1 and lines[0].startswith(f"{recipe}: {message}"), lines


# --- 2, 3. files: damaged, unsafe, a full disk --------------------------------------------------

def _checkpoint(tmp_path: Path) -> Path:
    net = build_actor(SMALL)
    return save_checkpoint(tmp_path / "best.pt", {"model_config": net.config,
                                                  "state_dict": net.state_dict()})


def test_a_flipped_byte_inside_a_checkpoint_is_detected(tmp_path):
    path = _checkpoint(tmp_path)
    read_checkpoint(path)  # the control: the intact file loads
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01  # inside a weight tensor: torch's zip reader misses it
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=f"{re.escape(str(path))} is damaged"):
        read_checkpoint(path)


def test_a_truncated_checkpoint_is_refused_by_name(tmp_path):
    path = _checkpoint(tmp_path)
    os.truncate(path, path.stat().st_size // 2)
    with pytest.raises(CheckpointError, match=f"{re.escape(str(path))} cannot be read"):
        read_checkpoint(path)


class _Exploit:
    """A pickle that runs a command when unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_checkpoint_that_would_run_code_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    torch.save({"kind": "cirl_trl/imitation-actor", "version": 2, "x": _Exploit(marker)}, path)
    with pytest.raises(CheckpointError, match="cannot be read safely"):
        read_checkpoint(path)
    plain = tmp_path / "evil.pkl"
    plain.write_bytes(pickle.dumps(_Exploit(marker)))
    with pytest.raises(CheckpointError, match="cannot be read safely"):
        read_checkpoint(plain)
    assert not marker.exists()


def _limited(code: str, limit_bytes: int, cwd: Path) -> subprocess.CompletedProcess:
    """Run ``code`` in a process whose files cannot grow past ``limit_bytes`` (a full disk)."""
    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write fails instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd,
                          preexec_fn=limit, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.slow
def test_a_checkpoint_write_on_a_full_disk_keeps_the_previous_file(tmp_path):
    path = _checkpoint(tmp_path)
    before = path.read_bytes()
    result = _limited(f"""
        import torch
        from cirl_trl.checkpoints import save_checkpoint
        from cirl_trl.errors import CheckpointError
        try:
            save_checkpoint({str(path)!r}, {{"w": torch.zeros(1_000_000)}})
        except CheckpointError as err:
            print("refused:", err)
        """, 100_000, tmp_path)
    assert "refused: cannot write" in result.stdout, result.stderr
    assert path.read_bytes() == before and not path.with_name("best.pt.tmp").exists()
    read_checkpoint(path)


def _frames(n: int, first_episode: int = 0) -> TensorDict:
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[-1] = True
    return TensorDict({
        "image": torch.randint(0, 256, (n, 8, 12, 3), dtype=torch.uint8),
        "command": torch.zeros(n, dtype=torch.int64), "weather_id": torch.ones(n).long(),
        "task_id": torch.zeros(n).long(), "town_id": torch.zeros(n).long(),
        "perturbed": torch.zeros(n, dtype=torch.bool),
        "episode": torch.full((n,), first_episode), "next": {"done": done}}, [n])


def test_a_sealed_data_set_detects_a_flipped_byte_by_file_name(tmp_path):
    writer = DemoWriter(tmp_path / "d", 40)
    writer.append(_frames(40))
    manifest = writer.seal()
    assert set(manifest["sha256"]) == set(manifest["file_bytes"])
    load_demos(tmp_path / "d")  # the control: sealed and intact
    image = tmp_path / "d" / "frames" / "image.memmap"
    data = bytearray(image.read_bytes())
    data[100] ^= 0xFF
    image.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=rf"{re.escape(str(image))} is corrupted"):
        load_demos(tmp_path / "d")


def test_an_append_unseals_and_a_finished_collection_seals(tmp_path):
    writer = DemoWriter(tmp_path / "d", 80)
    writer.append(_frames(40))
    writer.seal()
    writer.append(_frames(40, first_episode=1))
    assert json.loads((tmp_path / "d" / MANIFEST).read_text())["sha256"] is None
    load_demos(tmp_path / "d")  # unsealed: the sizes are checked, no checksum
    manifest = collect_demos(tmp_path / "c", 60, {"town": "town1"}, [{"task": "straight"}],
                             {"fraction": 0.0}, workers=1, envs_per_worker=1,
                             steps_per_batch=30, progress=False)
    assert manifest["frames"] == 60 and set(manifest["sha256"]) == set(manifest["file_bytes"])


@pytest.mark.slow
def test_growing_a_data_set_past_a_full_disk_loses_nothing(tmp_path):
    writer = DemoWriter(tmp_path / "d", 40)
    writer.append(_frames(40))
    before = load_demos(tmp_path / "d")[0].clone()
    result = _limited(f"""
        from cirl_trl.data.demos import DemoWriter
        from cirl_trl.errors import DatasetError
        try:
            DemoWriter({str(tmp_path / "d")!r}, 100_000)   # ~29 MB of images
        except DatasetError as err:
            print("refused:", err)
        """, 2_000_000, tmp_path)
    assert "refused: cannot allocate" in result.stdout, result.stderr
    frames, manifest = load_demos(tmp_path / "d")
    assert manifest["capacity"] == 40 and not (tmp_path / "d" / "frames.new").exists()
    assert torch.equal(frames.get("image"), before.get("image"))


@pytest.mark.slow
def test_a_manifest_write_on_a_full_disk_keeps_the_frames_of_the_last_write(tmp_path):
    writer = DemoWriter(tmp_path / "d", 400)  # frames allocated in full now
    writer.append(_frames(40))
    result = _limited(f"""
        import torch
        from tensordict import TensorDict
        from cirl_trl.data.demos import DemoWriter
        from cirl_trl.errors import DatasetError
        n = 40
        done = torch.zeros(n, 1, dtype=torch.bool); done[-1] = True
        batch = TensorDict({{"image": torch.zeros(n, 8, 12, 3, dtype=torch.uint8),
            "command": torch.zeros(n).long(), "weather_id": torch.ones(n).long(),
            "task_id": torch.zeros(n).long(), "town_id": torch.zeros(n).long(),
            "perturbed": torch.zeros(n, dtype=torch.bool), "episode": torch.ones(n).long(),
            "next": {{"done": done}}}}, [n])
        try:
            DemoWriter({str(tmp_path / "d")!r}, 400).append(batch)
        except DatasetError as err:
            print("refused:", err)
        """, 200, tmp_path)
    assert "refused: cannot write" in result.stdout, result.stderr
    frames, manifest = load_demos(tmp_path / "d")
    assert manifest["frames"] == 40 and frames.shape == (40,)
    assert DemoWriter(tmp_path / "d", 400).append(_frames(40, 1)) == 40  # and it goes on


# --- 4. numerical guards ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "d"
    collect_demos(path, 200, {"town": "town1"}, [{"task": "navigation"}], {"fraction": 0.0},
                  workers=1, envs_per_worker=2, steps_per_batch=50, progress=False)
    return path


def _with_nan_speed(demos: Path, path: Path, every: int) -> Path:
    frames, _ = load_demos(demos)
    frames = frames.clone()
    speed = frames.get("speed")
    speed[::every] = float("nan")
    DemoWriter(path, frames.shape[0]).append(frames)
    return path


def _il(**changes) -> dict:
    return {**IL, "steps": 30, "batch_size": 8, "eval_every_steps": 30, "log_every_steps": 10,
            "validation_fraction": 0.0, **changes}


def _transforms() -> dict:
    return {k: instantiate(ENV.transforms[k]) for k in ("image", "crop")}


def test_a_nan_in_the_data_stops_imitation_naming_the_step(demos, tmp_path):
    data = _with_nan_speed(demos, tmp_path / "nan", every=1)
    with pytest.raises(NumericalError, match=r"imitation step 1: loss, gradient is not finite"):
        train_imitation(data, tmp_path / "run", SMALL, _transforms(), _il(), progress=False)
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_nonfinite_skip_trains_on_without_the_bad_batches(demos, tmp_path):
    data = _with_nan_speed(demos, tmp_path / "nan", every=50)
    summary, net = train_imitation(data, tmp_path / "run", SMALL, _transforms(),
                                   _il(nonfinite="skip"), progress=False)
    assert summary["steps"] == 30 and 0 < summary["skipped_batches"] < 30
    assert all(torch.isfinite(p).all() for p in net.parameters())


def test_a_diverging_critic_stops_ddpg_naming_the_update(tmp_path):
    cfg = _compose("train_rl", *PENDULUM, "rl.critic_optimizer.lr=1e35")
    with pytest.raises(NumericalError, match=r"ddpg update step \d+: loss_value"):
        train_ddpg(cfg, tmp_path, progress=False)


def test_skipping_stops_after_too_many_bad_updates_in_a_row(tmp_path):
    cfg = _compose("train_rl", *PENDULUM, "rl.critic_optimizer.lr=1e35", "rl.nonfinite=skip")
    with pytest.raises(NumericalError, match=f"{MAX_SKIPS_IN_A_ROW} batches in a row"):
        train_ddpg(cfg, tmp_path, progress=False)


def test_a_nonfinite_action_is_stopped_before_it_is_driven():
    guard = FiniteActions()
    guard.frames = 120
    fine = TensorDict({"action": torch.zeros(4, 3)}, [4])
    assert guard(fine) is fine
    bad = TensorDict({"action": torch.tensor([[0.0, 0.5, 0.0], [float("nan"), 1.0, 0.0]])}, [2])
    with pytest.raises(NumericalError, match=r"frame 120: the policy's action is not finite "
                                             r"\(\[nan, 1\.0, 0\.0\]\)"):
        guard(bad)


# --- 5. fuzzing -------------------------------------------------------------------------------

def test_fuzzing_every_driver_breaks_no_invariant():
    report = fuzz(2 * len(DRIVERS) * 150, seed=1, towns=["town1", "town2"],
                  tasks=["straight", "navigation_dynamic"], weathers=["HardRainSunset"],
                  max_episode_steps=150)
    assert report["exceptions"] == 0 and report["violations"] == 0, report["examples"]
    assert report["steps"] == 2 * len(DRIVERS) * 150
    assert set(report["counts"]["driver"]) == set(DRIVERS)
    assert set(report["counts"]["town"]) == {"town1", "town2"}
    assert set(report["counts"]["labels"]) == {"on", "off"}  # label rendering fuzzed too


def test_the_invariant_checks_catch_a_car_off_the_map():
    """The control: the checks can fail."""
    env = TownEnv({"town": "town1", "task": "straight", "pose_index": 0})
    env.reset(seed=0)
    obs, reward, _, _, info = env.step(np.array([0.0, 0.5, 0.0]))
    assert check_step(env, obs, reward, info, env.budget_s, 0.1) == []
    env.ego.position = env.town.bounds_max + 50.0
    assert any("left the map" in b for b in check_step(env, obs, reward, info, env.budget_s,
                                                       0.1))
    assert any("time budget" in b for b in check_step(env, obs, reward, info, env.budget_s + 5,
                                                      0.1))


def test_the_invariant_checks_catch_labels_that_do_not_fit_the_image():
    env = TownEnv({"town": "town2", "task": "one_turn", "pose_index": 3, "labels": True})
    env.reset(seed=0)
    obs, reward, _, _, info = env.step(np.array([0.0, 0.5, 0.0]))
    assert check_step(env, obs, reward, info, env.budget_s, 0.1) == []
    for bad in (obs["labels"][1:], obs["labels"] + 200):
        broken = check_step(env, {**obs, "labels": bad}, reward, info, env.budget_s, 0.1)
        assert any(b.startswith("labels ") for b in broken), broken


# --- 6. determinism ---------------------------------------------------------------------------

def test_the_same_seed_scores_the_same_bit_for_bit():
    torch.manual_seed(0)
    policy = make_actor(build_actor(SMALL).eval())
    traffic = {"town": "town1", "vehicles": 10, "pedestrians": 20}  # the random parts
    args = (policy, traffic, ["training"], ["one_turn"], 1,
            [instantiate(ENV.transforms[k]) for k in ("image", "crop")], False, False, 1, 1, 3)
    first = evaluate(*args, weathers=["HardRainNoon"])
    second = evaluate(*args, weathers=["HardRainNoon"])
    assert json.dumps(first, sort_keys=True) == json.dumps(second, sort_keys=True)
    assert first["training"]["one_turn"]["episodes"] == 1


# --- kills ------------------------------------------------------------------------------------

@pytest.mark.slow
def test_imitation_killed_mid_run_resumes_to_the_same_step(demos, tmp_path):
    run = tmp_path / "run"
    args = [sys.executable, "recipes/train_il.py", f"data_path={demos}", "il.steps=200",
            "il.batch_size=8", "il.eval_every_steps=20", "il.validation_fraction=0.2",
            "num_threads=1", f"hydra.run.dir={run}"]
    last = run / "checkpoints" / "last.pt"
    kill_when(args, last.exists, "checkpoint", settle_s=0.3)  # well into the next writes
    killed_at = read_checkpoint(last)["step"]
    assert 20 <= killed_at < 200
    result = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert read_checkpoint(last)["step"] == 200
    read_checkpoint(run / "checkpoints" / "best.pt")
    assert not list(run.glob("checkpoints/*.tmp"))
