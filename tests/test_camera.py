"""The ego camera: turned with the car, objects painted exactly, labels matching colours."""

from __future__ import annotations

import numpy as np
import pytest

from cirl_trl.envs.camera import Camera
from cirl_trl.envs.raster import CLASS_COLOURS, SemanticClass, town_raster
from cirl_trl.envs.town_env import TownEnv, observe_towns


def _env() -> TownEnv:
    env = TownEnv({"task": "navigation_dynamic", "pose_index": 2})
    env.reset(seed=0)
    return env


def test_labels_line_up_with_colours_pixel_for_pixel():
    env = _env()
    for _ in range(15):
        env.step(np.array([0.1, 0.5, 0.0]))
        args = (env.raster, env.ego.position, env.ego.heading, *env._agents)
        colours = env.camera.render(*args)
        labels = env.camera.render(*args, semantic=True)
        assert np.array_equal(CLASS_COLOURS[labels], colours)


def test_objects_cover_exactly_the_pixels_whose_centres_they_contain():
    env = _env()
    rng = np.random.default_rng(0)
    pos, heading = env.ego.position, env.ego.heading
    boxes = np.column_stack([pos + rng.uniform(-15, 15, (6, 2)), rng.uniform(-3, 3, 6),
                             np.full(6, 4.5), np.full(6, 2.0)])
    dots = np.column_stack([pos + rng.uniform(-15, 15, (9, 2)), np.full(9, 0.3)])
    labels = env.camera.render(env.raster, pos, heading, boxes, dots, semantic=True)
    x, y = env.camera.world_points(pos, heading)
    expected_vehicle = np.zeros(x.shape, dtype=bool)
    for bx, by, bh, length, width in boxes:
        dx, dy = x - bx, y - by
        expected_vehicle |= ((np.abs(dx * np.cos(bh) + dy * np.sin(bh)) <= length / 2)
                             & (np.abs(-dx * np.sin(bh) + dy * np.cos(bh)) <= width / 2))
    ego = labels.ravel() == SemanticClass.EGO
    assert np.array_equal((labels.ravel() == SemanticClass.VEHICLE), expected_vehicle & ~ego
                          & ~(labels.ravel() == SemanticClass.PEDESTRIAN))
    painted = labels.ravel() == SemanticClass.PEDESTRIAN
    assert painted.sum() >= 1  # some of the dots are in view and never lost between pixels


def test_the_car_looks_up_the_image():
    raster = town_raster("town1")
    cam = Camera(80, 96, 0.5, 0.75, 4.5, 2.0)
    position = np.array([150.0, 94.0])
    for heading in (0.0, np.pi / 2, -2.0):
        ahead = position + 10.0 * np.array([np.cos(heading), np.sin(heading)])
        dot = np.array([[*ahead, 0.3]])
        labels = cam.render(raster, position, heading, np.zeros((0, 5)), dot, semantic=True)
        rows, cols = np.nonzero(labels == SemanticClass.PEDESTRIAN)
        assert rows.mean() == pytest.approx(60 - 20, abs=1.0)  # 10 m = 20 px above the car
        assert cols.mean() == pytest.approx(48, abs=1.0)
        ego_rows, _ = np.nonzero(labels == SemanticClass.EGO)
        assert ego_rows.min() > rows.max()


def test_positive_steer_turns_right_on_screen():
    env = TownEnv({"task": "straight", "pose_index": 0, "terminate_on_collision": False})
    env.reset(seed=0)
    start = env.ego.heading
    for _ in range(5):
        env.step(np.array([0.0, 1.0, 0.0]))
    for _ in range(5):
        env.step(np.array([0.5, 0.3, 0.0]))
    # a growing heading turns towards +y, the car's right in highway-env's y-down frame
    assert env.ego.heading > start + 0.05


def test_towns_observed_together_see_what_each_sees_alone():
    """A scoring batch renders and weathers its towns together (``observe_towns``): towns of
    two models, under two weathers, one with labels, in traffic, each see their own view."""
    towns = [TownEnv({"town": town, "weather": weather, "task": "navigation_dynamic",
                      "pose_index": pose, "labels": True})
             for town, weather, pose in (("town1", "ClearNoon", 2), ("town1", "HardRainNoon", 5),
                                         ("town2", "ClearNoon", 1), ("town1", "ClearNoon", 7))]
    for k, town in enumerate(towns):
        town.reset(seed=k)
    painted = 0
    for _ in range(12):
        for town in towns:
            town.advance(np.array([0.2, 0.6, 0.0]))
        together = observe_towns(towns)
        for town, seen in zip(towns, together, strict=True):
            alone = observe_towns([town])[0]
            assert seen.keys() == alone.keys()
            for key in seen:
                assert np.array_equal(seen[key], alone[key]), key
            painted += int((seen["labels"] == SemanticClass.VEHICLE).sum())
    assert painted > 0  # other cars were in view
