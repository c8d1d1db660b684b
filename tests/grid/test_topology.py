"""Protection zones and energization, checked on hand-traced cases."""

import numpy as np
import pytest

from marl_restore.grid import energized, load_feeder


def _comp(f, name):
    return f.components.names.index(name)


def test_intact_everything_served():
    for name in ("ieee13", "ieee123"):
        f = load_feeder(name)
        e = energized(f)
        assert e.served_kw == pytest.approx(f.total_load_kw)
        assert len(e.buses) == f.n_buses


def test_lateral_fault_trips_its_fuse_only():
    f = load_feeder("ieee13")
    # a pole on 684-652 (fused lateral inside the 671-684 lateral): 652 and 611 are behind F_671684?
    # 684652 has its own fuse, so only bus 652 goes dark.
    e = energized(f, [_comp(f, "pole:684652:1")] if "pole:684652:1" in f.components.names else ["ug:684652"])
    assert "652" not in e.buses
    assert {"684", "611", "671", "675"} <= e.buses
    assert e.served_kw == pytest.approx(3466.0 - 128.0)


def test_main_feeder_fault_trips_breaker():
    f = load_feeder("ieee13")
    e = energized(f, ["pole:650632:1"])
    assert e.served_kw == 0.0
    assert e.buses == frozenset({"SourceBus"})  # only the bus upstream of the breaker


def test_transformer_fuse():
    f = load_feeder("ieee13")
    e = energized(f, ["xfmr:XFM1"])
    assert "634" not in e.buses and "633" in e.buses
    assert e.served_kw == pytest.approx(3466.0 - 400.0)


def test_service_transformer_drops_only_its_load():
    f = load_feeder("ieee13")
    e = energized(f, ["xfmr:675"])
    assert "675" in e.buses  # the bus stays energized
    assert e.served_kw == pytest.approx(3466.0 - (485 + 68 + 290))


def test_switch_isolation_restores_upstream_123():
    f = load_feeder("ieee123", protection="published")
    # a fault on a main-line pole below Sw2 (13-152 -> 52 ...) trips the breaker: all out
    line = next(b.name for b in f.branches if b.from_bus == "152" and b.kind == "line")  # 152-52
    pole = next(n for n in f.components.names if n.startswith(f"pole:{line}:"))
    e = energized(f, [pole])
    assert e.served_kw == 0.0
    # opening Sw2 (13-152) isolates everything below 152 and restores the rest
    e2 = energized(f, [pole], {"Sw2": False})
    assert 0 < e2.served_kw < f.total_load_kw
    assert "13" in e2.buses and "152" not in e2.buses


def test_tie_backfeed_123():
    f = load_feeder("ieee123")
    topo = f.topology
    # open Sw2 and close Sw7: buses below 152 are fed back from 151-300 if that path reaches them
    sw = topo.switch_states_array({"Sw2": False, "Sw7": True})
    assert topo.is_radial(sw)
    e = energized(f, None, sw)
    assert e.served_kw == pytest.approx(f.total_load_kw)  # still all fed, through the tie
    # closing Sw7 with Sw2 closed would form a loop
    normal = topo.switch_states_array(None)
    s7 = topo.switch_names.index("Sw7")
    assert not topo.closing_keeps_radial(normal, s7)
    opened = topo.switch_states_array({"Sw2": False})
    assert topo.closing_keeps_radial(opened, s7)


def test_energized_accepts_masks_and_rejects_bad_names():
    f = load_feeder("ieee13")
    mask = np.zeros(f.components.n, bool)
    mask[_comp(f, "xfmr:XFM1")] = True
    assert energized(f, mask).served_kw == energized(f, ["xfmr:XFM1"]).served_kw
    with pytest.raises(KeyError, match="unknown component"):
        energized(f, ["pole:nope"])
    with pytest.raises(KeyError, match="unknown switch"):
        energized(f, None, {"SwX": True})


def test_midline_recloser_keeps_the_upstream_part_lit_123():
    """Sectionalizing scheme: the same fault below 152 trips recloser R1 (on 152-52), not the breaker: the
    1515 kW not below R1 stay served (3490 - 1975 kW below R1 in the normal state)."""
    f = load_feeder("ieee123")
    line = next(b.name for b in f.branches if b.from_bus == "152" and b.kind == "line")
    pole = next(n for n in f.components.names if n.startswith(f"pole:{line}:"))
    e = energized(f, [pole])
    assert e.served_kw == pytest.approx(3490.0 - 1975.0)
    assert "13" in e.buses and "152" in e.buses and "52" not in e.buses
    t = f.topology
    tr = t.trips(t.faulted_sections(t.damage_mask([pole])), t.normal_switch_closed)
    assert [t.device_names[d] for d in tr] == ["R1"]


def test_published_protection_is_the_0_2_scheme():
    pub, full = load_feeder("ieee13", protection="published"), load_feeder("ieee13")
    assert pub.topology.switch_names == ("671692",) and len(pub.topology.fuse_names) == 5
    assert set(full.topology.switch_names) == {"671692", "D_632633", "D_670671"}
    assert "R1" in full.topology.device_names and "R1" not in pub.topology.device_names
    assert pub.components.names == full.components.names  # devices add no components
