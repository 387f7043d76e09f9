"""The forward camera: real renders of the town from the ego car's bonnet."""

from __future__ import annotations

import numpy as np
import pytest
from _conf import option
from omegaconf import OmegaConf

from cirl_trl.config import _check_town
from cirl_trl.envs.forward_camera import (
    BUILDING_HEIGHT_M,
    CAMERA_AHEAD_M,
    ForwardCamera,
    facade_colours,
    kind_colours,
)
from cirl_trl.envs.raster import CLASS_COLOURS, PX_PER_M, SemanticClass, pack_rgb
from cirl_trl.envs.town_env import TownEnv
from cirl_trl.envs.weathers import WEATHERS, Weather
from cirl_trl.errors import ConfigError

FORWARD = {"kind": "forward"}
ROAD = (SemanticClass.ROAD, SemanticClass.LANE_MARKING, SemanticClass.JUNCTION)
NO_DOTS, NO_BOXES = np.zeros((0, 3)), np.zeros((0, 5))


def _straight() -> TownEnv:
    env = TownEnv({"task": "straight", "pose_index": 0, "camera": FORWARD})
    env.reset(seed=0)
    return env


def _render(env: TownEnv, boxes: np.ndarray = NO_BOXES, dots: np.ndarray = NO_DOTS,
            semantic: bool = True) -> np.ndarray:
    return env.camera.render(env.raster, env.ego.position, env.ego.heading, boxes, dots,
                             semantic=semantic)


def _ahead(env: TownEnv, distance_m: float) -> np.ndarray:
    heading = env.ego.heading
    return env.ego.position + distance_m * np.array([np.cos(heading), np.sin(heading)])


def _horizon_row(env: TownEnv) -> int:
    """The first image row whose centre column looks down at the ground."""
    rise = env.camera._rise.reshape(env.camera.shape)[:, env.camera.shape[1] // 2]
    return int(np.argmax(rise < 0))


def _vehicle(env: TownEnv, distance_m: float) -> np.ndarray:
    return np.array([[*_ahead(env, distance_m), env.ego.heading, 4.5, 2.0]])


def test_the_road_ahead_lies_below_the_horizon_in_the_image_centre():
    env = _straight()
    labels = _render(env)
    horizon = _horizon_row(env)
    assert 5 < horizon < env.camera.shape[0] // 2  # pitched down: more ground than sky
    centre = labels[horizon + 4:, 90:110]
    assert np.isin(centre, ROAD).mean() > 0.95
    assert not np.isin(labels[:horizon], ROAD).any()  # nothing drivable above the horizon


def test_a_vehicle_ahead_covers_pixels_and_hides_the_road_behind_it():
    env = _straight()
    empty, labels = _render(env), _render(env, _vehicle(env, 10.0))
    car = labels == SemanticClass.VEHICLE
    assert car.sum() > 100 and car[:, 90:110].any()
    assert np.isin(empty[car], ROAD).mean() > 0.5  # those pixels showed the road before
    assert (np.isin(labels, ROAD).sum() < np.isin(empty, ROAD).sum())
    image = _render(env, _vehicle(env, 10.0), semantic=False)
    assert (image[car] == CLASS_COLOURS[SemanticClass.VEHICLE]).all()


@pytest.mark.parametrize(("car_m", "person_m"), [(7.0, 15.0), (15.0, 7.0)])
def test_the_nearer_object_hides_the_farther_one(car_m, person_m):
    env = _straight()
    car, person = _vehicle(env, car_m), np.array([[*_ahead(env, person_m), 0.4]])
    alone = {"car": _render(env, car) == SemanticClass.VEHICLE,
             "person": _render(env, dots=person) == SemanticClass.PEDESTRIAN}
    both = _render(env, car, person)
    near, far = ("car", "person") if car_m < person_m else ("person", "car")
    label = {"car": SemanticClass.VEHICLE, "person": SemanticClass.PEDESTRIAN}
    overlap = alone[near] & alone[far]
    assert overlap.sum() > 10
    assert (both[alone[near]] == label[near]).all()  # wherever the near one is, it wins
    assert (both == label[far]).sum() == (alone[far] & ~alone[near]).sum()


def test_a_building_beside_the_road_shows_facade_pixels_standing_on_the_ground():
    env = _straight()
    image, labels = _render(env, semantic=False), _render(env)
    packed = pack_rgb(image)
    facade_rgb = pack_rgb(facade_colours(env.raster.look))
    facade = np.isin(packed, facade_rgb)
    horizon = _horizon_row(env)
    for side in (slice(0, 20), slice(180, 200)):  # both sides of a town street
        wall = facade[:, side]
        assert wall[:horizon].mean() > 0.5  # above the horizon: the facade, not the sky
        assert wall[horizon:].any()  # and down to the ground in front of it
        assert (labels[:, side][wall] == SemanticClass.BUILDING).all()
    assert (np.isin(packed, facade_rgb[2:])).any()  # windows


@pytest.mark.parametrize("town", ["town1", "town2"])
def test_labels_and_image_agree_pixel_for_pixel_while_driving_in_traffic(town: str):
    """Each ground class shows its own colours in the town's look (its texture variants'
    too), agents theirs, props a pole's, trunk's or the town's crown colour."""
    env = TownEnv({"town": town, "task": "navigation_dynamic", "pose_index": 2,
                   "camera": FORWARD, "terminate_on_collision": False})
    env.reset(seed=0)
    other = ForwardCamera(**env.config["camera"]["forward"])  # no shared geometry
    seen: set[int] = set()
    for _ in range(30):
        env.step(np.array([0.0, 0.5, 0.0]))
        args = (env.raster, env.ego.position, env.ego.heading, *env._agents)
        image, labels = env.camera.render(*args), other.render(*args, semantic=True)
        seen |= set(np.unique(labels).tolist())
        packed = pack_rgb(image)
        look = env.raster.look
        palette = pack_rgb(look.palette)
        for cls in (*ROAD, SemanticClass.SIDEWALK, SemanticClass.VERGE,
                    SemanticClass.VEHICLE, SemanticClass.PEDESTRIAN):
            assert np.isin(packed[labels == cls], palette[look.code_class == cls]).all()
        prop = labels == SemanticClass.PROP
        # poles, trunks, crowns
        assert np.isin(packed[prop], pack_rgb(kind_colours(look)[2:])).all()
    assert {SemanticClass.ROAD, SemanticClass.SIDEWALK, SemanticClass.BUILDING,
            SemanticClass.PROP} <= seen


def test_a_car_standing_still_sees_the_traffic_move_and_the_town_stay():
    """The camera keeps what a pose sees of the town; the boxes are drawn anew each frame,
    and a new pose, town or layer is drawn from scratch: every view is a fresh camera's."""
    env = TownEnv({"task": "navigation_dynamic", "pose_index": 1, "camera": FORWARD,
                   "terminate_on_collision": False})
    env.reset(seed=0)
    town2 = TownEnv({"town": "town2", "task": "straight", "pose_index": 0, "camera": FORWARD})
    town2.reset(seed=0)
    ahead = _vehicle(env, 12.0)
    views = []
    for pose_env, boxes, layer in [(env, ahead, "colours"), (env, NO_BOXES, "colours"),
                                   (env, ahead, "labels"), (town2, NO_BOXES, "labels"),
                                   (env, ahead + np.array([[0, 0, 0.5, 0, 0]]), "labels")]:
        args = (pose_env.raster, pose_env.ego.position, pose_env.ego.heading, boxes, NO_DOTS)
        fresh = ForwardCamera(**env.config["camera"]["forward"])
        view = env.camera.render_layer(*args, layer)
        np.testing.assert_array_equal(view, fresh.render_layer(*args, layer))
        views.append(view)
    assert not np.array_equal(views[0], views[1])  # the car ahead, then gone
    assert not np.array_equal(views[2], views[4])  # the car turned
    # driving off, then braking to a stand in traffic: the others move on
    poses = set()
    for step in range(30):
        env.step(np.array([0.0, 0.6, 0.0]) if step < 5 else np.array([0.0, 0.0, 1.0]))
        args = (env.raster, env.ego.position, env.ego.heading, *env._agents)
        fresh = ForwardCamera(**env.config["camera"]["forward"])
        np.testing.assert_array_equal(env.camera.render_layer(*args, "codes"),
                                      fresh.render_layer(*args, "codes"))
        poses.add(env.ego.position.tobytes())
    assert env.ego.speed == 0 and 5 <= len(poses) < 30


def test_a_standing_car_draws_traffic_behind_and_before_a_tree_as_a_fresh_camera_does():
    """Standing, the props are drawn once and only the traffic again: a car passing behind
    a tree and then in front of it is hidden and shown as in a fresh camera's view."""
    env = TownEnv({"task": "navigation_dynamic", "pose_index": 17, "camera": FORWARD})
    env.reset(seed=0)
    cam, heading = env.camera, env.ego.heading
    toward = np.array([np.cos(heading), np.sin(heading)])
    offset = env.raster.props[:, :2] - (env.ego.position + CAMERA_AHEAD_M * toward)
    ahead = offset @ toward
    across = np.abs(offset @ np.array([-toward[1], toward[0]]))
    tree = np.flatnonzero((ahead > 8) & (ahead < 25) & (across < 0.45 * ahead)
                          & (env.raster.props[:, 2] > 0.5))[0]
    ray = offset[tree] / np.linalg.norm(offset[tree])
    codes = cam._town_paint(env.raster).kind_codes
    views = []
    for step_m in (None, 6.0, 3.0, -3.0):  # no car; behind the tree, then before it
        boxes = NO_BOXES if step_m is None else np.array(
            [[*(env.raster.props[tree, :2] + step_m * ray), heading + np.pi / 2, 4.5, 2.0]])
        args = (env.raster, env.ego.position, heading, boxes, NO_DOTS)
        view = cam.render_layer(*args, "codes")
        fresh = ForwardCamera(**env.config["camera"]["forward"])
        np.testing.assert_array_equal(view, fresh.render_layer(*args, "codes"))
        views.append(view)
    tree_pixels = np.isin(views[0], codes[2:])
    assert tree_pixels.sum() > 20
    # the car behind the tree shows beside it and leaves the tree's pixels to it; in
    # front, it covers some of them
    assert (views[1] == codes[0]).any() and np.isin(views[1][tree_pixels], codes[2:]).all()
    assert (views[3][tree_pixels] == codes[0]).any()


@pytest.mark.parametrize("town", ["town1", "town2"])
def test_the_observation_is_the_views_codes_weathered_and_classed(town: str):
    """The env weathers the forward view's appearance codes in one gather (``colour_codes``):
    exactly the weather applied to the colour image, and the labels are the codes'
    classes, in a rainy weather whose textures change with the frame."""
    env = TownEnv({"town": town, "task": "navigation_dynamic", "pose_index": 1,
                   "camera": FORWARD, "weather": "HardRainNoon", "labels": True,
                   "terminate_on_collision": False})
    env.reset(seed=0)
    other = ForwardCamera(**env.config["camera"]["forward"])
    for _ in range(6):
        obs, *_ = env.step(np.array([0.0, 0.6, 0.0]))
        args = (env.raster, env.ego.position, env.ego.heading, *env._agents)
        colours = other.render(*args)
        assert np.array_equal(obs["image"], env.weather.apply(colours, env.frame))
        assert np.array_equal(obs["labels"], other.render(*args, semantic=True))
        codes = other.render_layer(*args, "codes")
        palette, code_class = other.appearance(env.raster)
        assert np.array_equal(palette[codes], colours)
        assert np.array_equal(code_class[codes], obs["labels"])
    with pytest.raises(ValueError, match="layer='depth'; valid: colours, labels, codes"):
        other.render_layer(*args, "depth")


def test_every_weather_applies_to_the_forward_image():
    env = _straight()
    image = _render(env, semantic=False)
    assert image.shape == (88, 200, 3)
    for name in WEATHERS.values():
        out = Weather.from_name(name, env.camera.shape).apply(image, 3)
        assert out.shape == image.shape and out.dtype == np.uint8
    obs, _ = TownEnv({"weather": "HardRainSunset", "camera": FORWARD}).reset(seed=0)
    assert obs["image"].shape == (88, 200, 3)


@pytest.mark.parametrize(("forward", "message"), [
    ({"pitch_down_deg": -40.0}, "forward.pitch_down_deg=-40.0: at fov_deg=100.0 and 88 x 200 "
                                "px it must be in (-27.4, 62.6)"),
    ({"pitch_down_deg": 70.0}, "forward.pitch_down_deg=70.0"),
    ({"fov_deg": 0.0}, "forward.fov_deg=0.0: must be a number in (0, 180)"),
    ({"fov_deg": -10}, "forward.fov_deg=-10: must be a number in (0, 180)"),
    ({"fov_deg": 180}, "forward.fov_deg=180: must be a number in (0, 180)"),
    ({"height_px": 8}, "forward.height_px=8 cannot be rendered; use an integer in [16, 512]"),
    ({"width_px": 1000}, "forward.width_px=1000 cannot be rendered"),
    ({"width_px": 200.5}, "forward.width_px=200.5 cannot be rendered"),
    ({"mount_height_m": 0.0}, "forward.mount_height_m=0.0: must be a number in (0.5, 5)"),
])
def test_bad_forward_settings_give_one_error_naming_the_key_value_and_range(forward, message):
    with pytest.raises(ValueError) as err:
        TownEnv({"camera": {"kind": "forward", "forward": forward}})
    assert message in str(err.value) and "\n" not in str(err.value)


def test_an_unknown_camera_kind_lists_the_valid_ones():
    with pytest.raises(ValueError, match="kind='fisheye'; valid: top_down, forward"):
        TownEnv({"camera": {"kind": "fisheye"}})


@pytest.mark.parametrize(("key", "value", "message"), [
    ("kind", "fisheye", "camera.kind='fisheye': must be one of top_down, forward"),
    ("forward.fov_deg", 0, "camera.forward.fov_deg=0.0: must be in (0, 180)"),
    ("forward.pitch_down_deg", -40, "camera.forward.pitch_down_deg=-40: at fov_deg=100.0"),
    ("forward.height_px", 600, "camera.forward.height_px=600: must be in [16, 512]"),
])
def test_the_config_check_names_a_bad_forward_setting(key, value, message):
    cfg = OmegaConf.create({"env": option("env/town")})
    camera = cfg.env.base_env.config.camera
    camera.kind = "forward"
    OmegaConf.update(camera, key, value)
    with pytest.raises(ConfigError) as err:
        _check_town(cfg)
    assert message in str(err.value)


@pytest.mark.parametrize("town", ["town1", "town2"])
def test_the_wall_runs_are_the_pixels_whose_ray_is_between_the_ground_and_the_roof(town: str):
    """The sorted-runs wall lookup against its per-pixel definition, facade codes too:
    windows only in the town's window rows (its storeys and shop fronts)."""
    env = TownEnv({"town": town, "task": "navigation_dynamic", "pose_index": 2,
                   "camera": FORWARD})
    env.reset(seed=0)
    cam = env.camera
    # each pixel's fan ray, back from the sort key (ray * span + rise)
    ray = np.empty(cam._rise.shape, np.intp)
    ray[cam._wall_order] = np.rint((cam._wall_key - cam._rise[cam._wall_order])
                                   / cam._ray_key[1, 0])
    heading = env.ego.heading
    camera = env.ego.position + CAMERA_AHEAD_M * np.array([np.cos(heading), np.sin(heading)])
    building = (env.raster.classes == SemanticClass.BUILDING).ravel()
    index = (np.array([[np.cos(heading), -np.sin(heading), 0.0],
                       [np.sin(heading), np.cos(heading), 0.0]])
             @ cam._points[:, cam._ground_count:].astype(float))
    col, row = (index + (PX_PER_M * (env.ego.position - env.raster.origin))[:, None]).astype(int)
    samples = building.take(row * env.raster.classes.shape[1] + col, mode="clip")
    paint = cam._town_paint(env.raster)
    hit, wall_m, facade = cam._cast_walls(env.raster, paint,
                                          samples.reshape(len(cam._fan_ids), -1), camera,
                                          np.cos(heading), np.sin(heading))
    wall, code, _ = cam._wall_pixels(paint, hit, wall_m, facade)
    height = cam.mount_height_m + cam._rise * wall_m[ray]
    expected = hit[ray] & (height >= 0) & (height <= BUILDING_HEIGHT_M)
    assert expected.sum() > 1000 and np.array_equal(np.sort(wall), np.flatnonzero(expected))
    rows = env.raster.look.facade.window_rows(BUILDING_HEIGHT_M)
    in_window_row = ((height[wall, None] > rows[:, 0]) & (height[wall, None] < rows[:, 1])
                     ).any(axis=1)
    window = paint.facade_codes[2]
    assert not (code[~in_window_row] == window).any()
    assert (code[in_window_row] == window).mean() > 0.2  # window bays


def test_each_ground_pixel_is_the_pixel_that_sees_its_ground_point():
    camera = ForwardCamera(**TownEnv.default_config()["camera"]["forward"])
    ground = np.flatnonzero(camera._ground_m < camera.max_range_m)
    reach_m = camera._ground_m[ground]
    ahead_m = CAMERA_AHEAD_M + reach_m * camera._rays[ground, 0]
    right_m = reach_m * camera._rays[ground, 1]
    assert np.array_equal(camera.ground_pixels(ahead_m, right_m), ground)
    # behind the camera, beside it, and beyond its range no pixel sees the ground
    assert (camera.ground_pixels(np.array([0.0, 5.0, 100.0]), np.array([0.0, 30.0, 0.0]))
            == -1).all()
