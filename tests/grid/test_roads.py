"""grid.roads: the jittered street grid, arterials, removed locals, attachment and circuity."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from marl_restore.grid import load_feeder
from marl_restore.grid.roads import LOCAL_SPEED_FACTOR, ROAD_CLASSES, RoadGraph, build_road_graph


@pytest.fixture(scope="module")
def f13():
    return load_feeder("ieee13")


def _grid_shape(feeder, spacing, margin=0.5):
    pts = np.vstack([feeder.bus_xy_km, [[d.x_km, d.y_km] for d in feeder.depots]])
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    return lo, int(math.ceil((hi[0] - lo[0]) / spacing)) + 1, int(math.ceil((hi[1] - lo[1]) / spacing)) + 1


def test_grid_size_and_jitter(f13):
    r = build_road_graph(f13, spacing_km=0.8)
    lo, nx, ny = _grid_shape(f13, 0.8)
    assert r.n_nodes == nx * ny
    gi, gj = np.divmod(np.arange(r.n_nodes), ny)
    ideal = np.stack([lo[0] + gi * 0.8, lo[1] + gj * 0.8], axis=1)
    off = np.abs(r.xy_km - ideal)
    assert off.max() <= 0.15 * 0.8 + 1e-12  # jitter of at most 15 % of a block
    assert off.std() > 0.03 * 0.8           # and really jittered (uniform on +-0.12 km: std 0.069)


def test_segments_classes_and_lengths(f13):
    r = build_road_graph(f13, spacing_km=0.8, arterial_every=3)
    _, nx, ny = _grid_shape(f13, 0.8)
    a, b = r.edges[:, 0], r.edges[:, 1]
    assert (a < b).all()
    ai, aj = np.divmod(a, ny)
    bi, bj = np.divmod(b, ny)
    horizontal = (aj == bj) & (bi == ai + 1)
    vertical = (ai == bi) & (bj == aj + 1)
    assert (horizontal | vertical).all()  # only grid neighbours
    arterial = np.where(horizontal, aj % 3 == 0, ai % 3 == 0)
    np.testing.assert_array_equal(r.road_class == 0, arterial)
    assert ROAD_CLASSES[0] == "arterial"
    np.testing.assert_allclose(r.length_km, np.linalg.norm(r.xy_km[a] - r.xy_km[b], axis=1))
    np.testing.assert_allclose(r.effective_length_km,
                               np.where(r.road_class == 0, r.length_km, r.length_km / LOCAL_SPEED_FACTOR))
    np.testing.assert_allclose(r.midpoints_km, 0.5 * (r.xy_km[a] + r.xy_km[b]))
    # every arterial of the full grid survives; about removed_share of all segments are removed locals
    rows, cols = sum(1 for j in range(ny) if j % 3 == 0), sum(1 for i in range(nx) if i % 3 == 0)
    full_arterial = rows * (nx - 1) + cols * (ny - 1)
    full = nx * (ny - 1) + ny * (nx - 1)
    assert int((r.road_class == 0).sum()) == full_arterial
    removed = full - r.n_edges
    assert removed == full - math.floor((1.0 - 0.12) * full)  # locals go until at most 88 % of the grid is left


def test_removed_share_zero_keeps_the_full_grid(f13):
    r = build_road_graph(f13, spacing_km=0.8, removed_share=0.0)
    _, nx, ny = _grid_shape(f13, 0.8)
    assert r.n_edges == nx * (ny - 1) + ny * (nx - 1)


def test_connected_even_with_many_removals(f13):
    r = build_road_graph(f13, spacing_km=0.8, removed_share=0.6)
    n = r.n_nodes
    adj = sp.csr_matrix((np.ones(r.n_edges), (r.edges[:, 0], r.edges[:, 1])), shape=(n, n))
    assert connected_components(adj, directed=False)[0] == 1
    assert r.n_edges >= n - 1


def test_adjacency_weights_and_open_mask(f13):
    r = f13.roads
    adj = r.adjacency()
    assert (adj != adj.T).nnz == 0
    k = 5
    i, j = r.edges[k]
    assert adj[i, j] == pytest.approx(r.effective_length_km[k])
    mask = np.ones(r.n_edges, bool)
    mask[k] = False
    assert r.adjacency(mask)[i, j] == 0 and r.adjacency(mask).nnz == adj.nnz - 2


def test_components_and_depots_attach_to_their_nearest_node(f13):
    r = f13.roads
    d = np.linalg.norm(f13.components.xy_km[:, None, :] - r.xy_km[None], axis=2)
    np.testing.assert_array_equal(r.component_node, d.argmin(1))
    np.testing.assert_allclose(r.component_leg_km, d.min(1))
    dep = np.array([[x.x_km, x.y_km] for x in f13.depots])
    dd = np.linalg.norm(dep[:, None, :] - r.xy_km[None], axis=2)
    np.testing.assert_array_equal(r.depot_node, dd.argmin(1))
    # a leg is at most half a jittered block diagonal
    spacing = f13.settings.road_spacing_km or f13.settings.territory_across_km / 10
    assert r.component_leg_km.max() <= (0.5 + 0.15) * spacing * math.sqrt(2)
    node, dist = r.nearest_node(np.array([r.xy_km[3, 0], r.xy_km[3, 1]]))
    assert node.tolist() == [3] and dist[0] == 0.0


def test_default_spacing_from_the_settings(f13):
    assert f13.settings.road_spacing_km == 0.75
    r = f13.roads
    lo, nx, ny = _grid_shape(f13, 0.75)
    assert r.n_nodes == nx * ny
    g = replace(f13.settings, road_spacing_km=0.0, territory_across_km=6.0)
    assert (g.road_spacing_km or g.territory_across_km / 10.0) == 0.6
    assert build_road_graph(f13, spacing_km=0.05).n_nodes == build_road_graph(f13, spacing_km=0.2).n_nodes  # floor


def test_deterministic_per_name_and_no_global_rng(f13):
    state = np.random.get_state()[1].copy()
    a = build_road_graph(f13)
    b = build_road_graph(f13)
    assert np.array_equal(np.random.get_state()[1], state)
    assert np.array_equal(a.edges, b.edges) and np.array_equal(a.xy_km, b.xy_km)
    other = build_road_graph(replace(f13, name="ieee13-copy"))
    assert other.n_nodes == a.n_nodes and not np.allclose(other.xy_km, a.xy_km)


@pytest.mark.parametrize("name", ["ieee13", "ieee123"])
def test_circuity_of_the_street_grid(name):
    """Network distance over straight line: about 1.2-1.3 (Newell 1980; O'Sullivan 1996)."""
    r = load_feeder(name).roads
    n = r.n_nodes
    e, w = r.edges, r.length_km
    adj = sp.csr_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
    src = np.random.default_rng(0).choice(n, 40, replace=False)
    dist = dijkstra(adj, directed=False, indices=src)
    straight = np.linalg.norm(r.xy_km[src][:, None] - r.xy_km[None], axis=2)
    far = straight > 2.0
    ratio = dist[far] / straight[far]
    assert ratio.min() >= 1.0 - 1e-9
    assert 1.15 <= ratio.mean() <= 1.40


def test_road_graph_is_a_frozen_record(f13):
    r = f13.roads
    assert isinstance(r, RoadGraph) and r.n_edges == len(r.edges) == len(r.length_km) == len(r.road_class)
    with pytest.raises(AttributeError):
        r.edges = None
