"""sim.routing: shortest open paths on a hand road graph, closures and the cache per road state."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from marl_restore.grid import load_feeder
from marl_restore.grid.roads import LOCAL_SPEED_FACTOR, RoadGraph
from marl_restore.sim.routing import Router

#     3
#    / \        0-1, 1-2: arterials (1 km);  0-3, 3-2: locals (sqrt 2 km);  2-4: a local dead end (3 km)
#   0 - 1 - 2 - - - 4
XY = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 1.0], [5.0, 0.0]])
EDGES = np.array([[0, 1], [1, 2], [0, 3], [2, 3], [2, 4]])
CLASS = np.array([0, 0, 1, 1, 1])
R2 = math.sqrt(2.0)
LOCAL = 1.0 / LOCAL_SPEED_FACTOR


@pytest.fixture()
def router():
    length = np.array([1.0, 1.0, R2, R2, 3.0])
    z = np.zeros(0)
    roads = RoadGraph(XY, EDGES, length, CLASS, z.astype(np.int64), z, z.astype(np.int64), z)
    return Router(roads)


def _open(*closed):
    m = np.ones(len(EDGES), bool)
    m[list(closed)] = False
    return m


def test_shortest_paths_by_hand(router):
    d = router.distances_km(0)
    assert d.tolist() == pytest.approx([0.0, 1.0, 2.0, R2 * LOCAL, 2.0 + 3.0 * LOCAL])
    assert router.path(0, 2) == [0, 1, 2]
    assert router.path(0, 4) == [0, 1, 2, 4]
    assert router.path(3, 3) == [3]
    assert router.path(4, 0) == [4, 2, 1, 0]
    eff, real, segs = router.path_profile([0, 1, 2, 4])
    assert segs == [0, 1, 4]
    assert eff.tolist() == pytest.approx([0.0, 1.0, 2.0, 2.0 + 3.0 * LOCAL])  # locals count 1 / 0.7 times
    assert real.tolist() == pytest.approx([0.0, 1.0, 2.0, 5.0])
    eff, real, segs = router.path_profile([2])
    assert segs == [] and eff.tolist() == [0.0] and real.tolist() == [0.0]
    assert router.path_profile([2, 3, 0])[2] == [3, 2]  # segments are found in either direction


def test_a_closure_detours_and_a_cut_makes_unreachable(router):
    router.set_open(_open(1))  # close 1-2: the detour over the locals through 3
    assert router.path(0, 2) == [0, 3, 2]
    assert router.distances_km(0)[2] == pytest.approx(2 * R2 * LOCAL)
    assert router.path_profile(router.path(0, 2))[1][-1] == pytest.approx(2 * R2)  # real km driven
    router.set_open(_open(1, 3))  # and 2-3: 2 and 4 are cut off from 0
    d = router.distances_km(0)
    assert np.isinf(d[2]) and np.isinf(d[4]) and d[3] == pytest.approx(R2 * LOCAL)
    assert router.path(0, 4) == [] and router.path(4, 2) == [4, 2]


def test_cache_is_per_road_state(router):
    assert router.version == 0
    d0 = router.distances_km(0)
    assert router.distances_km(0) is d0                  # cached
    router.set_open(np.ones(len(EDGES), bool))           # the same state: nothing changes
    assert router.version == 0 and router.distances_km(0) is d0
    mask = _open(1)
    router.set_open(mask)
    assert router.version == 1
    d1 = router.distances_km(0)
    assert d1 is not d0 and d1[2] == pytest.approx(2 * R2 * LOCAL) and d0[2] == 2.0
    mask[:] = False                                      # the router keeps its own copy of the mask
    assert router.open.tolist() == _open(1).tolist() and router.distances_km(0) is d1
    router.set_open(np.ones(len(EDGES), bool))           # reopened: a new version, the old distances again
    assert router.version == 2 and router.distances_km(0)[2] == pytest.approx(2.0)


def test_router_matches_networkx_on_a_feeder_with_closures():
    roads = load_feeder("ieee13").roads
    rng = np.random.default_rng(11)
    open_ = rng.random(roads.n_edges) > 0.15
    r = Router(roads)
    r.set_open(open_)
    g = nx.Graph()
    g.add_nodes_from(range(roads.n_nodes))
    for k in np.flatnonzero(open_):
        a, b = roads.edges[k]
        g.add_edge(int(a), int(b), w=float(roads.effective_length_km[k]))
    for a, b in rng.integers(0, roads.n_nodes, size=(25, 2)):
        path = r.path(int(a), int(b))
        if nx.has_path(g, int(a), int(b)):
            expected = nx.shortest_path_length(g, int(a), int(b), weight="w")
            assert r.distances_km(int(a))[b] == pytest.approx(expected)
            assert path[0] == a and path[-1] == b
            eff, _, segs = r.path_profile(path)
            assert eff[-1] == pytest.approx(expected) and all(open_[s] for s in segs)
        else:
            assert path == [] and np.isinf(r.distances_km(int(a))[b])
