"""How each town is painted: its semantic classes' colours, textures and facades.

The classes are the same in every town (the measurements and the perception net read
them); only their appearance differs, so that the benchmark's "new town" is new to the
eye as well as in its plan. The raster keeps an appearance code per pixel: codes
0..9 are the ``SemanticClass`` values themselves, codes from ``NUM_CLASSES`` on are a
look's texture variants, each of one class (``TownLook.code_class``) with its own colour
(``TownLook.palette``). A town without textures has codes equal to its classes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

RGB = tuple[int, int, int]


class SemanticClass(IntEnum):
    """What a pixel of the town shows; the camera can render these labels exactly."""

    BUILDING = 0
    VERGE = 1
    SIDEWALK = 2
    ROAD = 3
    JUNCTION = 4
    LANE_MARKING = 5
    PROP = 6
    VEHICLE = 7
    PEDESTRIAN = 8
    EGO = 9


NUM_CLASSES = len(SemanticClass)

# RGB colour of each class under ClearNoon (weathers change the picture afterwards): town1's
# look, and the colours of the labels' pictures in every town.
CLASS_COLOURS = np.array(
    [
        (126, 104, 92),  # building
        (86, 142, 64),  # verge
        (178, 178, 172),  # sidewalk
        (72, 72, 78),  # road
        (72, 72, 78),  # junction
        (255, 255, 255),  # lane marking (highway-env's white)
        (40, 84, 36),  # prop
        (196, 64, 52),  # vehicle
        (232, 190, 40),  # pedestrian
        (40, 120, 232),  # ego
    ],
    dtype=np.uint8,
)


@dataclass(frozen=True)
class Facade:
    """The building fronts the forward camera shows: a wall with rows of window bays."""

    wall: RGB
    """Colour of a sunlit wall (a wall facing along x is shaded to 80 %)."""
    window: RGB
    storey_m: float
    """Storey height [m]: a window row per storey, from the ground up."""
    window_m: tuple[float, float]
    """Bottom and top of each storey's window row, above the storey's floor [m]."""
    bay_m: float
    """Width of one window bay along a facade [m]."""
    window_span_m: tuple[float, float]
    """Where a window starts and ends along its bay [m]."""
    shopfront_m: tuple[float, float] | None = None
    """The ground floor's own window row (bottom, top) [m], wider; None: as the others."""
    shopfront_span_m: tuple[float, float] | None = None
    """Where a shop window starts and ends along its bay [m]."""

    def window_rows(self, building_height_m: float) -> np.ndarray:
        """(rows, 4): each window row's bottom and top [m] and its span along the bay [m],
        the ground floor first; rows are cut at the roof."""
        floors = np.arange(0.0, building_height_m - self.window_m[0], self.storey_m)
        rows = np.tile([*self.window_m, *self.window_span_m], (len(floors), 1))
        rows[:, :2] += floors[:, None]
        if self.shopfront_m is not None:
            rows[0] = [*self.shopfront_m, *self.shopfront_span_m]
        rows[:, :2] = np.minimum(rows[:, :2], building_height_m)
        return rows


@dataclass(frozen=True)
class TownLook:
    """A town's appearance. Colours are ClearNoon RGB; the agents (vehicles, pedestrians,
    the ego car) and the lane markings keep ``CLASS_COLOURS`` in every town."""

    building: RGB
    """Roofs, seen from above."""
    verge: RGB
    sidewalk: RGB
    road: RGB
    junction: RGB
    prop: RGB
    """Poles and trees from above; the trees' crowns in the forward camera."""
    facade: Facade
    roof_shades: tuple[RGB, ...] = ()
    """Further roof colours: each building lot takes one of ``building`` and these."""
    roof_seam: RGB | None = None
    """The parapets between building lots; None: lots meet without one."""
    lot_m: tuple[float, float] = (12.0, 9.0)
    """Size of a building lot along x and y [m] (a grid over the town)."""
    paving: RGB | None = None
    """Second shade of the sidewalks' slabs, in a checkerboard; None: plain sidewalks."""
    slab_m: float = 1.0
    """Side of a paving slab [m]."""
    texture_seed: int = 0
    """Seeds which roof shade each lot takes."""

    @property
    def textures(self) -> tuple[tuple[SemanticClass, RGB], ...]:
        """The texture variants after the classes, as (class, colour): the codes from
        ``NUM_CLASSES`` on, in the order ``roof_codes``, ``seam_code``, ``paving_code``."""
        extra = [(SemanticClass.BUILDING, rgb) for rgb in self.roof_shades]
        extra += [(SemanticClass.BUILDING, rgb) for rgb in (self.roof_seam,) if rgb]
        extra += [(SemanticClass.SIDEWALK, rgb) for rgb in (self.paving,) if rgb]
        return tuple(extra)

    @property
    def roof_codes(self) -> tuple[int, ...]:
        """The codes a lot's roof may take: ``BUILDING``'s own, then the shades'."""
        return (SemanticClass.BUILDING,
                *range(NUM_CLASSES, NUM_CLASSES + len(self.roof_shades)))

    @property
    def seam_code(self) -> int | None:
        return NUM_CLASSES + len(self.roof_shades) if self.roof_seam else None

    @property
    def paving_code(self) -> int | None:
        return NUM_CLASSES + len(self.textures) - 1 if self.paving else None

    @functools.cached_property
    def palette(self) -> np.ndarray:
        """(codes, 3) uint8: the ClearNoon colour of every appearance code."""
        classes = CLASS_COLOURS.copy()
        for cls in (SemanticClass.BUILDING, SemanticClass.VERGE, SemanticClass.SIDEWALK,
                    SemanticClass.ROAD, SemanticClass.JUNCTION, SemanticClass.PROP):
            classes[cls] = getattr(self, cls.name.lower())
        extra = np.array([rgb for _, rgb in self.textures], dtype=np.uint8).reshape(-1, 3)
        return np.concatenate([classes, extra])

    @functools.cached_property
    def code_class(self) -> np.ndarray:
        """(codes,) uint8: the ``SemanticClass`` of every appearance code."""
        return np.array([*SemanticClass, *(cls for cls, _ in self.textures)], dtype=np.uint8)


def _class_rgb(cls: SemanticClass) -> RGB:
    r, g, b = (int(v) for v in CLASS_COLOURS[cls])
    return r, g, b


LOOKS: dict[str, TownLook] = {
    # plain: grey pavements, green verges, brown roofs and walls, no textures
    "town1": TownLook(
        building=_class_rgb(SemanticClass.BUILDING), verge=_class_rgb(SemanticClass.VERGE),
        sidewalk=_class_rgb(SemanticClass.SIDEWALK), road=_class_rgb(SemanticClass.ROAD),
        junction=_class_rgb(SemanticClass.JUNCTION), prop=_class_rgb(SemanticClass.PROP),
        facade=Facade(wall=_class_rgb(SemanticClass.BUILDING), window=(64, 72, 88),
                      storey_m=3.2, window_m=(1.0, 2.2), bay_m=4.0,
                      window_span_m=(1.2, 2.8))),
    # a southern town: sandy slabs, dry ochre verges, blue-grey roofs in lots, darker
    # asphalt, olive trees, brick fronts with tall narrow windows over shop windows
    "town2": TownLook(
        building=(104, 116, 132), verge=(164, 146, 88), sidewalk=(206, 192, 164),
        road=(52, 52, 58), junction=(52, 52, 58), prop=(72, 104, 40),
        facade=Facade(wall=(146, 84, 64), window=(44, 56, 72), storey_m=3.6,
                      window_m=(1.2, 2.6), bay_m=3.0, window_span_m=(0.9, 2.1),
                      shopfront_m=(0.4, 2.8), shopfront_span_m=(0.3, 2.7)),
        roof_shades=((90, 102, 120), (122, 130, 142)), roof_seam=(70, 76, 88),
        lot_m=(12.0, 9.0), paving=(188, 174, 146), slab_m=1.0, texture_seed=2),
}
"""Every town's look, by town name."""


def town_look(name: str) -> TownLook:
    """The look of the town called ``name``."""
    if name not in LOOKS:
        raise ValueError(f"no look for town {name!r}; towns with a look: {', '.join(LOOKS)}")
    return LOOKS[name]
