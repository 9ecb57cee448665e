"""The twin's lane table against highway-env's own road network: every lane, coordinate and closest lane."""

import itertools

import numpy as np
import pytest

from mtd_ros.twin.dynamics import closest_lanes
from mtd_ros.twin.road import ROAD


@pytest.fixture(scope="module")
def network():
    from mtd_ros.sim.env import empty_road_network

    return empty_road_network()


def test_the_lanes_are_highway_envs_in_its_order(network):
    names = [(f, t, i) for f, to in network.graph.items() for t, lanes in to.items() for i in range(len(lanes))]
    assert list(ROAD.names) == names
    for k, name in enumerate(names):
        lane = network.get_lane(name)
        assert ROAD.length[k] == pytest.approx(lane.length, abs=1e-12)
        assert ROAD.priority[k] == lane.priority
        assert ROAD.speed_limit[k] == lane.speed_limit
        for s in np.linspace(-3, lane.length + 3, 7):
            x, y = ROAD.position(np.array(k), np.array(s))
            assert np.allclose([x, y], lane.position(s, 0.0), atol=1e-9)
            assert float(ROAD.heading_at(np.array(k), np.array(s))) == pytest.approx(lane.heading_at(s), abs=1e-12)


def test_coordinates_and_closest_lanes_agree_with_highway_env(network):
    rng = np.random.default_rng(0)
    points = rng.uniform(-40, 40, size=(400, 2))
    points[:100] = rng.uniform(-120, 120, size=(100, 2))
    headings = rng.uniform(-2 * np.pi, 2 * np.pi, size=400)
    s, lat = ROAD.coordinates(points[:, 0], points[:, 1])
    lanes = network.lanes_list()
    for n, point in enumerate(points):
        for k, lane in enumerate(lanes):
            assert np.allclose((s[n, k], lat[n, k]), lane.local_coordinates(point), atol=1e-9)
    ours = closest_lanes(headings, s, lat)
    theirs = [ROAD.number(network.get_closest_lane_index(p, h)) for p, h in zip(points, headings)]
    assert (ours == np.array(theirs)).mean() == 1.0


def test_the_neighbour_search_looks_on_the_lanes_highway_env_looks_on(network):
    for k, (f, t, i) in enumerate(ROAD.names):
        expected = [(f, t)] + [(t, nxt) for nxt in network.graph.get(t, {})]
        expected += [(g, f) for g, to in network.graph.items() if f in to]
        row = [ROAD.names[n][:2] for n in ROAD.search[k] if n >= 0]
        assert row == expected
        lane = network.get_lane((f, t, i))
        offsets = [0.0] + [lane.length] * len(network.graph.get(t, {}))
        offsets += [-network.get_lane((g, f, 0)).length for g, to in network.graph.items() if f in to]
        assert np.allclose(ROAD.search_offset[k][:len(offsets)], offsets)


def test_routes_lead_from_each_entry_to_each_exit(network):
    for a in range(4):
        for b in range(4):
            if a == b:
                continue
            path = network.shortest_path(f"ir{a}", f"o{b}")
            expected = [(f"o{a}", f"ir{a}")] + list(itertools.pairwise(path))
            assert [ROAD.names[n][:2] for n in ROAD.routes[a, b]] == expected
