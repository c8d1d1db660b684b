"""Feeder loading: published totals, structure, and malformed folders refused clearly."""

import shutil
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from marl_restore.grid import FeederFormatError, builtin_feeders, load_feeder

DATA = Path(__file__).resolve().parents[2] / "marl_restore" / "grid" / "data"


def test_builtin_feeders_listed():
    assert set(builtin_feeders()) >= {"ieee13", "ieee123"}


@pytest.mark.parametrize("name,kw,buses,source", [("ieee13", 3466.0, 16, "SourceBus"), ("ieee123", 3490.0, 130, "150")])
def test_published_totals(name, kw, buses, source):
    f = load_feeder(name)
    assert f.total_load_kw == pytest.approx(kw)
    assert f.n_buses == buses
    assert f.source_bus == source
    g = f.graph()
    assert nx.is_tree(g), "normal state must be radial and connected"


def test_ieee123_ties_open_and_loops():
    f = load_feeder("ieee123")
    assert set(f.tie_switches) == {"Sw7", "Sw8"}
    g = f.graph({"Sw7": True, "Sw8": True})
    assert g.number_of_edges() - g.number_of_nodes() + 1 == 2  # exactly two independent loops


def test_structure_ieee13():
    f = load_feeder("ieee13")
    kinds = {b.kind for b in f.branches}
    assert kinds == {"line", "switch", "transformer", "regulator"}
    reg = [b for b in f.branches if b.kind == "regulator"]
    assert len(reg) == 1 and reg[0].tap_pu == pytest.approx((1.0625 + 1.05 + 1.06875) / 3)
    assert {c.bus for c in f.capacitors} == {"675", "611"}
    assert [ld.name for ld in f.critical_loads] == ["645", "611", "652"]
    assert all(ld.customers >= 1 for ld in f.loads)
    ug = {b.name for b in f.branches if b.underground}
    assert ug == {"692675", "684652"}  # the cable linecodes mtx606 and mtx607


def test_territory_scale_and_depots():
    for name, across, n_dep in [("ieee13", 6.0, 3), ("ieee123", 10.0, 6)]:
        f = load_feeder(name)
        xy = f.bus_xy_km
        assert max(np.ptp(xy[:, 0]), np.ptp(xy[:, 1])) == pytest.approx(across)
        assert len(f.depots) == n_dep


def test_with_depots_copy():
    f = load_feeder("ieee13")
    g = f.with_depots([(0.0, 0.0), (1.0, 1.0)])
    assert len(g.depots) == 2 and len(f.depots) == 3
    assert g.roads.depot_node.shape == (2,)


def test_components_counts_and_classes():
    f13, f123 = load_feeder("ieee13"), load_feeder("ieee123")
    c13, c123 = f13.components.count_by_class(), f123.components.count_by_class()
    assert 25 <= c13["pole"] <= 35 and 140 <= c123["pole"] <= 165  # ~1 per 75 m of overhead line
    assert c13["switch"] == 1 and c123["switch"] == 8
    assert c123["regulator"] == 4 and c13["regulator"] == 1
    assert c13["underground"] == 2 and c13["substation_transformer"] == 1
    assert len(set(f123.components.names)) == f123.components.n


def test_road_graph_connected_and_attached():
    import scipy.sparse.csgraph as csg

    for name in ("ieee13", "ieee123"):
        f = load_feeder(name)
        r = f.roads
        assert csg.connected_components(r.adjacency(), directed=False)[0] == 1
        assert r.component_node.shape == (f.components.n,)
        assert r.depot_node.shape == (len(f.depots),)
        assert set(np.unique(r.road_class)) <= {0, 1} and (r.length_km > 0).all()
        # deterministic: a second build gives the same graph
        from marl_restore.grid.roads import build_road_graph

        r2 = build_road_graph(f)
        assert np.array_equal(r.edges, r2.edges) and np.allclose(r.xy_km, r2.xy_km)


def test_unknown_feeder_name():
    with pytest.raises(FileNotFoundError, match="neither a built-in feeder"):
        load_feeder("ieee999")


# ---------------------------------------------------------------- malformed folders

@pytest.fixture()
def folder(tmp_path):
    dst = tmp_path / "f13"
    shutil.copytree(DATA / "ieee13", dst)
    return dst


def _edit(path: Path, old: str, new: str, count: int = 1):
    text = path.read_text()
    assert old in text, f"{old!r} not in {path}"
    path.write_text(text.replace(old, new, count))


def _refused(folder, file, row, words):
    with pytest.raises(FeederFormatError) as ei:
        load_feeder(folder)
    err = ei.value
    assert Path(err.file).name == file, str(err)
    assert err.row == row, str(err)
    assert words in err.problem, str(err)


def test_copy_of_builtin_loads(folder):
    assert load_feeder(folder).total_load_kw == pytest.approx(3466.0)


def test_missing_file(folder):
    (folder / "loads.csv").unlink()
    _refused(folder, "loads.csv", None, "required file is missing")


def test_unknown_bus(folder):
    _edit(folder / "loads.csv", "634a,634,", "634a,999,")
    _refused(folder, "loads.csv", 2, "unknown bus '999'")


def test_duplicate_name(folder):
    _edit(folder / "loads.csv", "634b,634,", "634a,634,")
    _refused(folder, "loads.csv", 3, "duplicate name '634a'")


def test_non_numeric_value(folder):
    _edit(folder / "loads.csv", "634,1,1,wye,1,0.277,160,", "634,1,1,wye,1,0.277,lots,")
    _refused(folder, "loads.csv", 2, "'kw' = 'lots' is not a number")


def test_not_radial(folder):
    # an extra closed line 646-611 closes a loop
    with (folder / "lines.csv").open("a") as fh:
        fh.write("loop1,646,611,3,3,1,300,ft,true,mtx605,,,,,,,false,false\n")
    with (folder / "branches.csv").open("a") as fh:
        fh.write("Line.loop1,line,646,611,1,false,\n")
    _refused(folder, "branches.csv", 18, "not radial")


def test_no_source(folder):
    _edit(folder / "buses.csv", "SourceBus,200,400,115,1.2.3,3,true,true", "SourceBus,200,400,115,1.2.3,3,true,false")
    _refused(folder, "buses.csv", None, "no source bus")


def test_missing_column(folder):
    _edit(folder / "buses.csv", "base_kv_ll", "kv")
    _refused(folder, "buses.csv", 0, "missing column(s) base_kv_ll")


def test_unknown_critical_load(folder):
    _edit(folder / "critical_loads.csv", "652,clinic", "999,clinic")
    _refused(folder, "critical_loads.csv", 1, "unknown load '999'")


def test_disconnected_bus(folder):
    with (folder / "buses.csv").open("a") as fh:
        fh.write("lonely,0,0,4.16,1,1,true,false\n")
    _refused(folder, "branches.csv", None, "not connected to source")
