"""The modular pipeline: its rules on true labels drive fixed routes, its policy loads from a
perception checkpoint and scores through the suite."""

from __future__ import annotations

import json
import logging
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from _routes import SHORT_STRAIGHT
from torchrl.envs.utils import step_mdp

from cirl_trl.benchmark.policies import load_policy
from cirl_trl.envs.commands import Command
from cirl_trl.envs.raster import SemanticClass
from cirl_trl.envs.town_env import TownEnv, camera_view, make_camera
from cirl_trl.errors import CheckpointError
from cirl_trl.evaluation import run_episodes
from cirl_trl.evaluation.episodes import make_episode_env
from cirl_trl.models.precision import cpu_has_bfloat16, resolve_precision
from cirl_trl.modular.birds_eye import (
    BIRDS_EYE_M_PER_PX,
    BOTTOM_ROWS_UNREAD,
    BirdsEyeView,
    birds_eye_geometry,
)
from cirl_trl.modular.policy import STATE_KEY, ModularPolicy
from cirl_trl.modular.rules import (
    LEFT_TURN_RADIUS_M,
    RIGHT_TURN_RADIUS_M,
    UNSEEN,
    CameraGeometry,
    RuleDriver,
    initial_state,
    manoeuvre_path,
)
from cirl_trl.modular.segmentation import (
    SegmentationNet,
    fold_batch_norms,
    images_to_input,
    load_perception,
    predict_labels,
    save_perception,
)

ROOT = Path(__file__).resolve().parents[1]
CAMERA = TownEnv.default_config()["camera"]
SCORING = {"terminate_on_collision": False, "labels": True}


@pytest.mark.parametrize("kind, end, radius", [
    (Command.TURN_RIGHT, (7.0 + RIGHT_TURN_RADIUS_M, RIGHT_TURN_RADIUS_M), RIGHT_TURN_RADIUS_M),
    (Command.TURN_LEFT, (7.0 + LEFT_TURN_RADIUS_M, -LEFT_TURN_RADIUS_M), LEFT_TURN_RADIUS_M),
])
def test_a_turn_is_a_quarter_circle_from_the_junction_onto_the_exit_lane(kind, end, radius):
    path = manoeuvre_path(kind, junction_m=7.0)
    arc = path[(path[:, 0] > 7.0) & (np.abs(path[:, 1]) < radius - 1e-6)]
    centre = np.array([7.0, math.copysign(radius, end[1])])
    assert np.allclose(np.linalg.norm(arc - centre, axis=1), radius, atol=1e-6)
    # the exit run leaves at right angles from the arc's end
    exit_run = path[np.isclose(path[:, 0], end[0]) & (np.abs(path[:, 1]) >= radius)]
    assert len(exit_run) > 10 and np.allclose(exit_run[0], end, atol=0.3)


@pytest.mark.parametrize("town, task, poses", [
    ("town1", "one_turn", [0, 1, 2]),
    ("town2", "navigation", [0, 1]),
])
def test_the_rules_on_true_labels_complete_fixed_routes(town, task, poses):
    episodes = [{"town": town, "task": task, "pose_index": p, "weather": "ClearNoon"}
                for p in poses]
    outcomes = run_episodes(ModularPolicy(CAMERA), SCORING, episodes, envs_per_worker=len(poses),
                            workers=1, progress=False)
    assert [o["success"] for o in outcomes] == [True] * len(poses)
    assert all(o["collision_static"] == 0 and o["offroad"] == 0 for o in outcomes)


GROUND = [SemanticClass.VERGE, SemanticClass.SIDEWALK, SemanticClass.ROAD,
          SemanticClass.JUNCTION, SemanticClass.LANE_MARKING]


def test_the_forward_labels_seen_from_above_lie_where_the_top_down_camera_sees_them():
    env = TownEnv({"task": "navigation", "pose_index": 2, "labels": True,
                   "camera": {"kind": "forward"}})
    top_down = make_camera(CAMERA)
    view = BirdsEyeView(env.camera, CameraGeometry(CAMERA["height_px"], CAMERA["width_px"],
                                                   CAMERA["m_per_px"], CAMERA["ego_row_fraction"]))
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        truth = top_down.render(env.raster, env.ego.position, env.ego.heading, *env._agents,
                                semantic=True)
        mapped = view(obs["labels"][None])[0]
        # the ground both see (a wall or a car seen from the side lands behind its foot)
        both = np.isin(truth, GROUND) & np.isin(mapped, GROUND)
        assert both.sum() > 1000
        assert (mapped[both] == truth[both]).mean() > 0.8  # mirrored: 0.22
        assert (mapped[~view.seen.reshape(truth.shape)] == UNSEEN).all()
        for _ in range(20):
            obs, *_ = env.step(np.array([0.0, 0.5, 0.0]))


def test_a_row_whose_road_edge_is_not_seen_does_not_place_the_lane():
    driver = RuleDriver(CameraGeometry(CAMERA["height_px"], CAMERA["width_px"],
                                       CAMERA["m_per_px"], CAMERA["ego_row_fraction"]))
    road = np.full((1, CAMERA["height_px"], CAMERA["width_px"]), SemanticClass.SIDEWALK,
                   dtype=np.uint8)
    centre = CAMERA["width_px"] // 2
    road[:, :, centre - 4:centre + 10] = SemanticClass.ROAD  # 7 m: a two-lane road
    unseen = road.copy()
    unseen[:, :, centre + 10:] = UNSEEN  # the right edge lies where nothing is seen
    no_junction = np.full(1, np.nan)
    offset, slope, valid = driver.lane_line(road, no_junction)
    assert valid[0] and offset[0] == pytest.approx(10 * CAMERA["m_per_px"] - 2.25)
    assert slope[0] == pytest.approx(0.0)
    assert not driver.lane_line(unseen, no_junction)[2][0]


def test_the_rules_drive_a_straight_route_on_the_forward_camera():
    camera = {**CAMERA, "kind": "forward"}
    episodes = [{"task": "straight", "pose_index": SHORT_STRAIGHT}]
    outcome, = run_episodes(ModularPolicy(camera), {**SCORING, "camera": camera}, episodes,
                            workers=1, progress=False)
    assert outcome["success"] and not outcome["collided"]


def test_the_rules_turn_on_the_forward_camera():
    """One turn pose pairs 0 and 3 of town1: with the top-down camera's hand-over (3 m into
    the exit road) both end against the kerb; held to the end of the exit run, both turn."""
    camera = {**CAMERA, "kind": "forward"}
    episodes = [{"town": "town1", "task": "one_turn", "pose_index": p, "weather": "ClearNoon"}
                for p in (0, 3)]
    outcomes = run_episodes(ModularPolicy(camera), {**SCORING, "camera": camera}, episodes,
                            envs_per_worker=2, workers=1, progress=False)
    assert [o["success"] for o in outcomes] == [True, True]
    assert all(o["collision_static"] == 0 and o["offroad"] == 0 for o in outcomes)


def test_the_rules_drive_a_navigation_route_on_the_forward_camera():
    """Navigation pose pair 1 of town1: on the top-down camera's 0.5 m cells the lane
    estimate after its first left turn is 0.07 rad off the road, and the car drives off it
    steering straight; on the forward map's finer cells it completes the route."""
    camera = {**CAMERA, "kind": "forward"}
    policy = ModularPolicy(camera)
    assert policy.driver.geometry.m_per_px == BIRDS_EYE_M_PER_PX < CAMERA["m_per_px"]
    outcome, = run_episodes(policy, {**SCORING, "camera": camera},
                            [{"town": "town1", "task": "navigation", "pose_index": 1,
                              "weather": "ClearNoon"}], workers=1, progress=False)
    assert outcome["success"] and outcome["offroad"] == 0 and not outcome["collided"]


def test_the_forward_map_covers_the_top_down_cameras_ground():
    top_down = CameraGeometry(CAMERA["height_px"], CAMERA["width_px"], CAMERA["m_per_px"],
                              CAMERA["ego_row_fraction"])
    fine = birds_eye_geometry(top_down)
    assert fine.height_px * fine.m_per_px == top_down.height_px * top_down.m_per_px
    assert fine.width_px * fine.m_per_px == top_down.width_px * top_down.m_per_px
    assert fine.ego_row * fine.m_per_px == top_down.ego_row * top_down.m_per_px


def test_the_forward_map_does_not_read_the_views_bottom_rows():
    policy = ModularPolicy({**CAMERA, "kind": "forward"})
    height, width = CAMERA["forward"]["height_px"], CAMERA["forward"]["width_px"]
    view = np.full((1, height, width), SemanticClass.ROAD, dtype=np.uint8)
    view[:, -BOTTOM_ROWS_UNREAD:] = SemanticClass.JUNCTION
    assert not (policy.birds_eye(view) == SemanticClass.JUNCTION).any()
    view[:] = SemanticClass.JUNCTION
    view[:, -BOTTOM_ROWS_UNREAD:] = SemanticClass.ROAD  # every other row is read
    assert (policy.birds_eye(view) == SemanticClass.JUNCTION).sum() == policy.birds_eye.seen.sum()


def test_episodes_of_a_stateful_policy_do_not_depend_on_their_batch():
    """The episode loop hands each env its own rules' state back, also once some envs of the
    batch have finished (the short route ends long before the long one)."""
    episodes = [{"town": "town1", "task": "straight", "pose_index": 0},
                {"town": "town1", "task": "one_turn", "pose_index": 4}]
    together = run_episodes(ModularPolicy(CAMERA), SCORING, episodes, envs_per_worker=2,
                            workers=1, progress=False)
    alone = run_episodes(ModularPolicy(CAMERA), SCORING, episodes, envs_per_worker=1, workers=1,
                         progress=False)
    assert together == alone and together[0]["steps"] < together[1]["steps"]


def test_the_rules_act_on_a_batch_of_envs_as_on_each_env_alone():
    """The rules are array operations over the envs of a batch: each env's actions and
    state are the ones it gets driven alone, through junctions and stops alike."""
    episodes = [{"town": "town1", "task": "one_turn", "pose_index": 1},
                {"town": "town1", "task": "navigation_dynamic", "pose_index": 3},
                {"town": "town2", "task": "navigation", "pose_index": 0}]
    env = make_episode_env(SCORING, episodes)
    policy = ModularPolicy(CAMERA)
    env.set_seed(0)
    td = env.reset()
    inputs, actions, states = [], [], []
    for _ in range(160):
        inputs.append({k: td.get(k).numpy().copy() for k in ("labels", "speed", "command",
                                                              "steer")})
        td = policy(td)
        actions.append(td.get("action").numpy().copy())
        states.append(td.get(STATE_KEY).numpy().copy())
        td = step_mdp(env.step(td))
    env.close()
    states = np.stack(states)
    assert (states[..., 0] != 0).any(axis=0).all()  # every env went through a manoeuvre
    for k in range(len(episodes)):
        state = initial_state(1)
        for t, seen in enumerate(inputs):
            action = policy.driver.act(seen["labels"][k:k + 1], seen["speed"][k:k + 1, 0],
                                       seen["command"][k:k + 1], seen["steer"][k:k + 1], state)
            np.testing.assert_allclose(action[0], actions[t][k], atol=1e-5)
            np.testing.assert_allclose(state[0], states[t, k], atol=1e-4)


@pytest.fixture
def perception_checkpoint(tmp_path) -> Path:
    """A segmentation net (untrained) saved as train_perception saves it, with an iou.json
    beside it as its run writes one."""
    torch.manual_seed(0)
    path = save_perception(tmp_path / "checkpoints" / "perception.pt",
                           SegmentationNet([4, 8]).eval(), {"trained_on": "test"})
    iou = {"training": {"mean_iou": 0.25, "per_class": {}, "frames": 8}}
    (tmp_path / "iou.json").write_text(json.dumps(iou))
    return path


def test_the_net_predicts_in_bfloat16_nearly_as_in_float32():
    env = TownEnv({"weather": "WetNoon"})
    images = [env.reset(seed=seed)[0]["image"] for seed in range(4)]
    env.close()
    torch.manual_seed(0)
    net = SegmentationNet().eval()
    exact = predict_labels(net, np.stack(images))
    fast = predict_labels(net, np.stack(images), precision="bfloat16")
    agree = float((exact == fast).float().mean())
    assert 0.9 < agree < 1.0, agree  # rounded, not another prediction
    with pytest.raises(ValueError, match="precision='float16': must be one of float32, "
                                         "bfloat16"):
        predict_labels(net, np.stack(images), precision="float16")
    with pytest.raises(ValueError, match="precision='half': must be one of auto, float32, "
                                         "bfloat16"):
        resolve_precision("half")


def test_the_scoring_net_with_its_batch_norms_folded_predicts_what_the_net_does():
    env = TownEnv({"weather": "WetNoon"})
    images = np.stack([env.reset(seed=seed)[0]["image"] for seed in range(4)])
    env.close()
    torch.manual_seed(0)
    net = SegmentationNet().eval()
    for norm in (m for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d)):
        norm.running_mean.uniform_(-0.5, 0.5)  # a trained net's statistics, not the identity
        norm.running_var.uniform_(0.5, 2.0)
        norm.weight.data.uniform_(0.5, 1.5)
        norm.bias.data.uniform_(-0.2, 0.2)
    folded = fold_batch_norms(net)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    with torch.no_grad():
        exact = net(images_to_input(images))
        fast = folded(images_to_input(images))
    torch.testing.assert_close(fast, exact, rtol=1e-4, atol=1e-4)
    assert float((exact.argmax(1) == fast.argmax(1)).float().mean()) > 0.999
    # the net itself is left as it was; the MP policy drives the folded copy
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    assert not any(isinstance(m, torch.nn.BatchNorm2d)
                   for m in ModularPolicy(CAMERA, net).net.modules())


def test_a_perception_checkpoint_loads_as_the_mp_policy(perception_checkpoint, caplog):
    loaded = load_policy(perception_checkpoint, TownEnv.default_config())
    assert loaded.method == "mp" and isinstance(loaded.module, ModularPolicy)
    assert loaded.module.in_keys[0] == "image" and loaded.env_config == {}
    assert loaded.module.precision == "float32"
    assert "bfloat16" not in caplog.text
    loaded = load_policy(perception_checkpoint, TownEnv.default_config(),
                         perception_precision="bfloat16")
    assert loaded.module.precision == "bfloat16"
    # bfloat16 on a CPU without its instructions is slower: said, with the faster setting
    warned = "perception_precision=float32 is faster here" in caplog.text
    assert warned == (not cpu_has_bfloat16())
    # auto: the format this CPU computes natively, said in the log
    caplog.clear()
    with caplog.at_level(logging.INFO):
        loaded = load_policy(perception_checkpoint, TownEnv.default_config(),
                             perception_precision="auto")
    native = "bfloat16" if cpu_has_bfloat16() else "float32"
    assert loaded.module.precision == native
    assert f"MP's net predicts in {native} on this CPU" in caplog.text
    assert "is faster here" not in caplog.text
    oracle = load_policy("mp_oracle", TownEnv.default_config())
    assert oracle.module.in_keys[0] == "labels" and oracle.env_config == {"labels": True}


@pytest.mark.slow
def test_the_evaluate_recipe_scores_mp_through_the_suite_and_shows_its_iou(
        perception_checkpoint, tmp_path):
    out = tmp_path / "score"
    result = subprocess.run(
        [sys.executable, "recipes/evaluate.py", f"policy={perception_checkpoint}",
         "conditions=[training]", "tasks=[straight]", "poses=1", "weathers=[ClearNoon]",
         "workers=1", "videos.per_condition=0", f"hydra.run.dir={out}"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert list(json.loads((out / "results.json").read_text())) == ["mp"]
    markdown = (out / "results.md").read_text()
    assert "mean IoU" in markdown and "| Training | 0.250 | 8 |" in markdown


def test_a_policy_is_refused_on_a_camera_it_did_not_learn_from(perception_checkpoint):
    forward = TownEnv.default_config()
    forward["camera"]["kind"] = "forward"
    # a checkpoint that records no camera learnt top-down, as every one before the forward
    for spec in (perception_checkpoint, "il"):
        with pytest.raises(CheckpointError, match="learnt from the camera kind=top_down, the "
                                                  "env has kind=forward"):
            load_policy(spec, forward)
    net, _ = load_perception(perception_checkpoint)
    recorded = save_perception(perception_checkpoint.parent / "recorded.pt", net, {
        "camera": camera_view(TownEnv.default_config()["camera"])})
    coarse = TownEnv.default_config()
    coarse["camera"]["m_per_px"] = 1.0
    with pytest.raises(CheckpointError, match=r"m_per_px=0\.5.*m_per_px=1\.0"):
        load_policy(recorded, coarse)
    assert load_policy(recorded, TownEnv.default_config()).method == "mp"


def test_a_file_that_is_no_policy_is_refused_naming_what_is_valid(tmp_path):
    stray = tmp_path / "notes.pt"
    torch.save({"kind": "something else"}, stray)
    for spec, reason in ((tmp_path / "missing.pt", "does not exist"),
                         (stray, "is not a cirl_trl/imitation-actor checkpoint")):
        with pytest.raises(CheckpointError, match=reason) as err:
            load_policy(spec, TownEnv.default_config())
        assert "mp_oracle" in str(err.value) and "perception.pt" in str(err.value)
