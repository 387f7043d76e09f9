"""The traffic of navigation_dynamic on the real towns: spawning, safety, liveness, cost."""

from __future__ import annotations

import copy
import timeit

import numpy as np
import pytest

from cirl_trl.envs.raster import PX_PER_M, SemanticClass, town_raster
from cirl_trl.envs.towns import load_town
from cirl_trl.envs.traffic import Traffic

COUNTS = {"town1": 20, "town2": 15}
"""CoRL2017 vehicle counts (50 pedestrians in both towns)."""
DT = 0.1


def _parked_off(town_name: str) -> np.ndarray:
    """An ego position well outside the town, where it meets nothing."""
    return load_town(town_name).bounds_min - 50.0


def _box_corners(boxes: np.ndarray) -> np.ndarray:
    """(n, 4, 2) corners of (n, 5) boxes x, y, heading, length, width."""
    x, y, h, length, width = boxes.T
    c, s = np.cos(h)[:, None], np.sin(h)[:, None]
    dl = np.array([0.5, 0.5, -0.5, -0.5]) * length[:, None]
    dw = np.array([0.5, -0.5, -0.5, 0.5]) * width[:, None]
    return np.stack([x[:, None] + dl * c - dw * s, y[:, None] + dl * s + dw * c], axis=-1)


def _boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(na, nb) bool: whether oriented boxes overlap (separating axis test)."""
    ca, cb = _box_corners(a), _box_corners(b)
    overlap = np.ones((len(a), len(b)), dtype=bool)
    for h, first in ((a[:, 2], True), (a[:, 2] + np.pi / 2, True),
                     (b[:, 2], False), (b[:, 2] + np.pi / 2, False)):
        axis = np.stack([np.cos(h), np.sin(h)], axis=-1)
        if first:  # one axis per box of a, tried against every box of b
            pa = np.einsum("ikd,id->ik", ca, axis)[:, None]
            pb = np.einsum("jkd,id->ijk", cb, axis)
        else:
            pa = np.einsum("ikd,jd->ijk", ca, axis)
            pb = np.einsum("jkd,jd->jk", cb, axis)[None]
        overlap &= (pa.max(-1) >= pb.min(-1)) & (pb.max(-1) >= pa.min(-1))
    return overlap


def _dots_in_boxes(boxes: np.ndarray, dots: np.ndarray) -> np.ndarray:
    """(n, m) bool: whether circles (m, 3) x, y, radius touch boxes (n, 5)."""
    rel = dots[None, :, :2] - boxes[:, None, :2]
    c, s = np.cos(boxes[:, 2])[:, None], np.sin(boxes[:, 2])[:, None]
    lon = np.abs(rel[..., 0] * c + rel[..., 1] * s) - boxes[:, 3:4] / 2
    lat = np.abs(rel[..., 1] * c - rel[..., 0] * s) - boxes[:, 4:5] / 2
    dist = np.hypot(np.maximum(lon, 0.0), np.maximum(lat, 0.0))
    return dist < dots[None, :, 2]


def _distance_to_segments(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(m,) distance [m] from each point to the nearest of (k, 2, 2) segments."""
    a, b = segments[None, :, 0], segments[None, :, 1]
    ab = b - a
    t = np.clip(np.sum((points[:, None] - a) * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0, 1)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - nearest, axis=-1).min(axis=1)


def test_the_traffics_of_a_town_share_its_tables_read_only() -> None:
    town = load_town("town1")
    a, b = Traffic(town, 20, 50), Traffic(town, 3, 0)
    assert a._conflict is b._conflict and a._edge_succ is b._edge_succ
    with pytest.raises(ValueError, match="read-only"):
        a._lane_len[0] = 0.0
    assert Traffic(load_town("town2"), 15, 50)._conflict.shape != a._conflict.shape


def test_negative_counts_raise() -> None:
    town = load_town("town1")
    with pytest.raises(ValueError, match=">= 0"):
        Traffic(town, -1, 50)
    with pytest.raises(ValueError, match=">= 0"):
        Traffic(town, 20, -1)


def test_step_before_reset_raises() -> None:
    with pytest.raises(RuntimeError, match="reset"):
        Traffic(load_town("town1"), 2, 2).step(DT, np.zeros(2), 0.0, 0.0)


@pytest.mark.parametrize("name", sorted(COUNTS))
def test_spawn_counts_and_clearance(name: str) -> None:
    town = load_town(name)
    traffic = Traffic(town, COUNTS[name], 50)
    # keep a road lane's middle clear, as the env does for the ego start
    lane = int(np.flatnonzero(~town.is_connector)[3])
    start = town.pose_on_lane(lane, town.lane_length[lane] / 2)[0]
    traffic.reset(np.random.default_rng(0), start[None], clear_radius_m=15.0)
    boxes, dots = traffic.vehicle_boxes(), traffic.pedestrian_dots()
    assert boxes.shape == (COUNTS[name], 5)
    assert dots.shape == (50, 3)
    assert traffic.vehicle_speeds_ms().shape == (COUNTS[name],)
    np.testing.assert_allclose(boxes[:, 3:], [[Traffic.VEHICLE_LENGTH_M,
                                              Traffic.VEHICLE_WIDTH_M]] * COUNTS[name])
    np.testing.assert_allclose(dots[:, 2], Traffic.PEDESTRIAN_RADIUS_M)
    lanes = traffic.vehicle_lanes
    assert not town.is_connector[lanes].any()
    assert np.linalg.norm(boxes[:, :2] - start, axis=1).min() >= 15.0
    assert np.linalg.norm(dots[:, :2] - start, axis=1).min() >= 15.0
    # road lanes are straight: distance along a lane is the distance between centres
    for i in range(len(lanes)):
        for j in range(i + 1, len(lanes)):
            if lanes[i] == lanes[j]:
                assert np.linalg.norm(boxes[i, :2] - boxes[j, :2]) >= 9.9


def test_zero_counts_step() -> None:
    traffic = Traffic(load_town("town2"), 0, 0)
    traffic.reset(np.random.default_rng(0), np.zeros((0, 2)))
    traffic.step(DT, np.zeros(2), 0.0, 0.0)
    assert traffic.vehicle_boxes().shape == (0, 5)
    assert traffic.pedestrian_dots().shape == (0, 3)


@pytest.mark.parametrize("name", sorted(COUNTS))
def test_300_seconds_safe_moving_and_on_their_ways(name: str) -> None:
    town = load_town(name)
    raster = town_raster(name)
    n = COUNTS[name]
    traffic = Traffic(town, n, 50)
    ego = _parked_off(name)
    traffic.reset(np.random.default_rng(1), ego[None])
    walkable = {SemanticClass.SIDEWALK}
    road = [SemanticClass.ROAD, SemanticClass.LANE_MARKING, SemanticClass.JUNCTION]
    previous = traffic.vehicle_lanes
    changed = np.zeros(n, dtype=bool)
    through_connector = np.zeros(n, dtype=bool)
    stopped_s, longest_stop_s = np.zeros(n), np.zeros(n)
    speeds, crossed = [], set()
    for k in range(3000):
        traffic.step(DT, ego, 0.0, 0.0)
        boxes, dots = traffic.vehicle_boxes(), traffic.pedestrian_dots()
        overlap = _boxes_overlap(boxes, boxes)
        np.fill_diagonal(overlap, False)
        assert not overlap.any(), f"vehicles {np.argwhere(overlap)[0]} overlap at step {k}"
        assert not _dots_in_boxes(boxes, dots).any(), f"a vehicle hits a pedestrian, step {k}"
        lanes = traffic.vehicle_lanes
        changed |= lanes != previous
        through_connector |= town.is_connector[lanes]
        previous = lanes
        v = traffic.vehicle_speeds_ms()
        speeds.append(v.mean())
        stopped_s = np.where(v < 0.1, stopped_s + DT, 0.0)
        longest_stop_s = np.maximum(longest_stop_s, stopped_s)
        # pedestrians: on sidewalks, or on the road only along a crosswalk
        col = ((dots[:, 0] - raster.origin[0]) * PX_PER_M).astype(int)
        row = ((dots[:, 1] - raster.origin[1]) * PX_PER_M).astype(int)
        cls = raster.classes[row, col]
        on_road = np.isin(cls, road)
        assert np.all(on_road | np.isin(cls, list(walkable))), f"pedestrian off-walk, step {k}"
        if on_road.any():
            to_crosswalk = _distance_to_segments(dots[on_road, :2], traffic.crosswalk_segments)
            assert to_crosswalk.max() < 1.5, f"pedestrian on the road off a crosswalk, step {k}"
            crossed.update(np.flatnonzero(on_road).tolist())
        if k % 100 == 0:  # vehicles drive on their lane centre lines
            for x, y, h in boxes[:, :3]:
                _, _, lateral = town.nearest_lane(np.array([x, y]), h)
                assert abs(lateral) < 0.3
    assert changed.all() and through_connector.all(), "every vehicle turns through a node"
    assert np.mean(speeds) * 3.6 > 10.0
    assert np.mean(speeds[-600:]) * 3.6 > 8.0, "traffic jammed in the last minute"
    assert longest_stop_s.max() < 60.0, "a vehicle waited a minute: deadlock"
    assert len(crossed) >= 10, "pedestrians cross roads"


def _first_vehicle_pose(traffic: Traffic) -> tuple[int, float]:
    town = traffic.town
    lane = int(traffic.vehicle_lanes[0])
    s, _ = town.lanes[lane].local_coordinates(traffic.vehicle_boxes()[0, :2])
    return lane, float(s)


def test_vehicle_stops_behind_a_stationary_ego() -> None:
    town = load_town("town1")
    traffic = Traffic(town, 1, 0)
    for seed in range(50):  # a spawn with room for the ego ahead, short of the stop line
        traffic.reset(np.random.default_rng(seed), np.zeros((0, 2)))
        lane, s = _first_vehicle_pose(traffic)
        if s + 30.0 < town.lane_length[lane] - 15.0:
            break
    ego_s = s + 30.0
    ego, heading = town.pose_on_lane(lane, ego_s)
    ego_box = np.array([[*ego, heading, Traffic.VEHICLE_LENGTH_M, Traffic.VEHICLE_WIDTH_M]])
    for _ in range(400):
        traffic.step(DT, ego, float(heading), 0.0)
        assert not _boxes_overlap(traffic.vehicle_boxes(), ego_box).any()
    assert int(traffic.vehicle_lanes[0]) == lane
    assert traffic.vehicle_speeds_ms()[0] < 0.05
    gap = ego_s - _first_vehicle_pose(traffic)[1] - Traffic.VEHICLE_LENGTH_M
    assert 1.0 < gap < 6.0


def test_vehicles_never_drive_into_an_ego_stopped_in_a_turn() -> None:
    town = load_town("town1")
    traffic = Traffic(town, 20, 0)
    # a right turn of a 4-way node, the tightest path through a junction
    node = "c1r1"
    lane = next(i for i, ln in enumerate(town.lane_node)
                if ln == node and town.lane_turn[i] > 0.5)
    ego, heading = town.pose_on_lane(lane, town.lane_length[lane] / 2)
    ego_box = np.array([[*ego, heading, Traffic.VEHICLE_LENGTH_M, Traffic.VEHICLE_WIDTH_M]])
    traffic.reset(np.random.default_rng(3), ego[None])
    closest = np.inf
    for k in range(1500):
        traffic.step(DT, ego, float(heading), 0.0)
        boxes = traffic.vehicle_boxes()
        assert not _boxes_overlap(boxes, ego_box).any(), f"a vehicle hit the ego at step {k}"
        closest = min(closest, float(np.linalg.norm(boxes[:, :2] - ego, axis=1).min()))
    assert closest < 8.0, "some vehicle came up to the ego"


def _states(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    traffic = Traffic(load_town("town2"), 15, 50)
    ego = _parked_off("town2")
    traffic.reset(np.random.default_rng(seed), ego[None])
    for _ in range(300):
        traffic.step(DT, ego, 0.0, 0.0)
    return traffic.vehicle_boxes(), traffic.pedestrian_dots(), traffic.vehicle_speeds_ms()


def test_same_seed_same_states_other_seed_other_states() -> None:
    a, b, c = _states(7), _states(7), _states(8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a[0], c[0])
    assert not np.allclose(a[1], c[1])


def test_a_copied_traffic_steps_on_as_the_original() -> None:
    """A Traffic's state lives in its batch's arrays (``TrafficBatch``); a deep copy (as a
    pickle makes) gets arrays of its own and steps on exactly as the original."""
    traffic = Traffic(load_town("town1"), 20, 50)
    ego = np.array(load_town("town1").pose_on_lane(0, 10.0)[0], dtype=float)
    traffic.reset(np.random.default_rng(3), ego[None])
    for _ in range(50):
        traffic.step(DT, ego, 0.0, 0.0)
    copied = copy.deepcopy(traffic)
    for _ in range(200):
        traffic.step(DT, ego, 0.0, 0.0)
        copied.step(DT, ego, 0.0, 0.0)
        np.testing.assert_array_equal(copied.vehicle_boxes(), traffic.vehicle_boxes())
        np.testing.assert_array_equal(copied.pedestrian_dots(), traffic.pedestrian_dots())


def test_step_cost() -> None:
    """Prints the cost of a step for CoRL2017's town1 traffic (no assertion on time)."""
    traffic = Traffic(load_town("town1"), 20, 50)
    ego = _parked_off("town1")
    traffic.reset(np.random.default_rng(0), ego[None])
    for _ in range(300):  # past the start, into steady traffic
        traffic.step(DT, ego, 0.0, 0.0)
    parked = timeit.repeat(lambda: traffic.step(DT, ego, 0.0, 0.0), number=300, repeat=5)

    def step_behind_car_0() -> None:  # the ego among the traffic, 9 m behind a car
        x, y, h = traffic.vehicle_boxes()[0, :3]
        behind = np.array([x - 9.0 * np.cos(h), y - 9.0 * np.sin(h)])
        traffic.step(DT, behind, h, float(traffic.vehicle_speeds_ms()[0]))

    among = timeit.repeat(step_behind_car_0, number=300, repeat=5)
    a, b = np.ones(20), np.ones(20)
    unit = timeit.repeat(lambda: a + b, number=3000, repeat=5)
    print(f"\nTraffic.step, 20 vehicles + 50 pedestrians: {min(parked) / 300 * 1e6:.0f} us "
          f"with the ego parked off the roads, {min(among) / 300 * 1e6:.0f} us with the ego "
          f"in the traffic (a 20-float numpy add: {min(unit) / 3000 * 1e6:.2f} us)")


def _pedestrian_on_a_crosswalk(offset_m: float) -> tuple[Traffic, complex, complex]:
    """One pedestrian of town1 halfway across a crosswalk, walking ``offset_m`` [m] beside
    its centre line; returns the traffic, its position and its walking direction."""
    traffic = Traffic(load_town("town1"), 0, 1)
    traffic.reset(np.random.default_rng(0), np.zeros((0, 2)))
    edge = int(np.flatnonzero(traffic._edge_is_cross)[0])
    traffic._edge[0], traffic._t[0] = edge, traffic._edge_len[edge] / 2
    traffic._walk_offset[0] = offset_m
    traffic._refresh_pedestrian(0, decided=True)
    traffic.batch.update_pedestrian_positions()
    return traffic, complex(traffic._pz[0]), complex(traffic._dir[0])


def _pedestrian(traffic: Traffic) -> complex:
    x, y, _ = traffic.pedestrian_dots()[0]
    return complex(x, y)


def test_a_pedestrian_walks_on_past_a_car_pulled_up_close() -> None:
    # inside the margin of a car stopped 0.35 m short of it, every step was refused and the
    # car waited for it to cross: both stood until the time-out
    traffic, start, walk = _pedestrian_on_a_crosswalk(0.0)
    facing = walk * 1j  # the car faces the pedestrian across its path
    centre = start - facing * (Traffic.VEHICLE_LENGTH_M / 2 + 0.35)
    ego_box = np.array([[centre.real, centre.imag, np.angle(facing), Traffic.VEHICLE_LENGTH_M,
                         Traffic.VEHICLE_WIDTH_M]])
    for _ in range(40):
        traffic.step(DT, np.array([centre.real, centre.imag]), float(np.angle(facing)), 0.0)
        assert not _dots_in_boxes(ego_box, traffic.pedestrian_dots()).any()
    assert ((_pedestrian(traffic) - start) * walk.conjugate()).real > 3.0


def test_a_blocked_pedestrian_turns_round_on_the_spot() -> None:
    # turning, it jumped to the other side of its line (0.6 m), into the car beside it
    traffic, start, walk = _pedestrian_on_a_crosswalk(0.3)
    centre = start + walk * (Traffic.VEHICLE_WIDTH_M / 2 + 1.0)  # across its path
    heading = float(np.angle(walk * 1j))
    previous, steps = start, []
    for _ in range(100):
        traffic.step(DT, np.array([centre.real, centre.imag]), heading, 0.0)
        steps.append(abs(_pedestrian(traffic) - previous))
        previous = _pedestrian(traffic)
    assert max(steps) < 1.6 * DT + 1e-9, "the pedestrian jumped"
    assert ((previous - start) * walk.conjugate()).real < -1.0, "it turned round and walked"


def test_a_car_in_a_junction_is_not_held_up_by_the_cars_behind_it() -> None:
    """A connector's s counts from its road lane's end, so a car queued near the start of
    that road lane is behind a car in the junction, never ahead of it (it was, and on
    town2's short roads the junction car braked for it and jammed the junction)."""
    town = load_town("town1")
    traffic = Traffic(town, 2, 0)
    traffic.reset(np.random.default_rng(0), np.zeros((0, 2)))
    connector = next(i for i, node in enumerate(town.lane_node) if node is not None)
    road = town.predecessors[connector][0]
    for car, lane, s, nxt in ((0, connector, 3.0, town.successors[connector][0]),
                              (1, road, 8.0, connector)):
        traffic._lane[car], traffic._s[car], traffic._v[car] = lane, s, 5.0
        traffic._next[car], traffic._next2[car] = nxt, town.successors[nxt][0]
        traffic._granted[car] = lane == road  # the car behind may follow it in
        traffic._refresh_car(car)
    traffic.batch.update_vehicle_poses()
    for _ in range(10):  # 1 s
        traffic.step(DT, _parked_off("town1"), 0.0, 0.0)
    assert traffic.vehicle_speeds_ms()[0] > 5.0
