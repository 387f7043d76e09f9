"""Each town's look: town2 painted its own way, town1 as it always was, labels unchanged."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cirl_trl.envs.camera import Camera
from cirl_trl.envs.forward_camera import facade_colours
from cirl_trl.envs.looks import CLASS_COLOURS, LOOKS, NUM_CLASSES, SemanticClass, town_look
from cirl_trl.envs.raster import town_raster
from cirl_trl.envs.town_env import TownEnv, observe_towns

STATIC = (SemanticClass.BUILDING, SemanticClass.VERGE, SemanticClass.SIDEWALK,
          SemanticClass.ROAD, SemanticClass.JUNCTION, SemanticClass.PROP)
TOWNS = tuple(LOOKS)


def test_town1_is_painted_in_the_class_colours_without_textures():
    look, raster = town_look("town1"), town_raster("town1")
    assert np.array_equal(look.palette, CLASS_COLOURS)
    assert np.array_equal(look.code_class, np.arange(NUM_CLASSES))
    assert raster.codes is raster.classes
    assert np.array_equal(raster.colours, CLASS_COLOURS[raster.classes])


def test_town2_colours_every_static_class_and_its_facades_its_own_way():
    town1, town2 = town_look("town1"), town_look("town2")
    for cls in STATIC:
        assert not np.array_equal(town1.palette[cls], town2.palette[cls]), cls.name
    assert not set(map(tuple, facade_colours(town1).tolist())) & set(
        map(tuple, facade_colours(town2).tolist()))
    rows1, rows2 = (look.facade.window_rows(10.0) for look in (town1, town2))
    assert rows1.shape != rows2.shape or not np.allclose(rows1, rows2)
    # what every town shares: the agents and the lane markings
    agents = [SemanticClass.LANE_MARKING, SemanticClass.VEHICLE, SemanticClass.PEDESTRIAN,
              SemanticClass.EGO]
    assert np.array_equal(town1.palette[agents], town2.palette[agents])


@pytest.mark.parametrize("town", TOWNS)
def test_codes_keep_the_classes_and_give_the_colours(town: str):
    raster = town_raster(town)
    assert np.array_equal(raster.look.code_class[raster.codes], raster.classes)
    assert np.array_equal(raster.colours, raster.look.palette[raster.codes])


def test_town2_roofs_are_tiled_in_lots_of_several_shades_and_its_sidewalks_paved():
    raster = town_raster("town2")
    look = raster.look
    roofs = raster.codes[raster.classes == SemanticClass.BUILDING]
    shares = np.bincount(roofs, minlength=len(look.palette))[list(look.roof_codes)] / roofs.size
    assert len(look.roof_codes) >= 3 and (shares > 0.1).all()  # every shade, widely used
    assert (roofs == look.seam_code).any()
    sidewalk = raster.codes[raster.classes == SemanticClass.SIDEWALK]
    assert 0.3 < (sidewalk == look.paving_code).mean() < 0.7  # a checkerboard of slabs


@pytest.mark.parametrize("town", TOWNS)
def test_every_class_stays_distinguishable_from_every_other(town: str):
    """Any colour of one class is at least 24 levels (in some channel) from any colour of
    another, so the perception net can still segment them; road and junction share
    asphalt in every town."""
    look = town_look(town)
    for a, b in itertools.combinations(SemanticClass, 2):
        if {a, b} == {SemanticClass.ROAD, SemanticClass.JUNCTION}:
            continue
        ca = look.palette[look.code_class == a].astype(int)
        cb = look.palette[look.code_class == b].astype(int)
        gap = np.abs(ca[:, None] - cb[None]).max(axis=-1).min()
        assert gap >= 24, (a.name, b.name, gap)


@pytest.mark.parametrize("weather", ["ClearNoon", "HardRainSunset"])
def test_the_top_down_fast_path_shows_town2_as_its_colour_render_does(weather: str):
    """Observed images are the weathered colour render (textures included) and observed
    labels the class render, in a batch of towns with traffic in view."""
    towns = [TownEnv({"town": "town2", "weather": weather, "task": "navigation_dynamic",
                      "pose_index": p, "labels": True, "terminate_on_collision": False})
             for p in (1, 2)]
    for k, town in enumerate(towns):
        town.reset(seed=k)
    textured = False
    for _ in range(12):
        for town in towns:
            town.step(np.array([0.0, 0.5, 0.0]))
        for town, obs in zip(towns, observe_towns(towns), strict=True):
            args = (town.raster, town.ego.position, town.ego.heading, *town._agents)
            colours = town.camera.render(*args)
            assert np.array_equal(obs["image"], town.weather.apply(colours, town.frame))
            assert np.array_equal(obs["labels"], town.camera.render(*args, semantic=True))
            textures = town.raster.look.palette[NUM_CLASSES:]
            textured |= (colours[:, :, None] == textures).all(axis=-1).any()
    assert textured


def test_unknown_names_are_refused():
    with pytest.raises(ValueError, match=r"'town9'.*town1, town2"):
        town_look("town9")
    camera = Camera(16, 16, 0.5, 0.75, 4.5, 2.0)
    with pytest.raises(ValueError, match="layer='classes'"):
        camera.render_batch(town_raster("town1"), np.zeros((1, 2)), np.zeros(1),
                            [np.zeros((0, 5))], [np.zeros((0, 3))], "classes")
