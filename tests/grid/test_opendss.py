"""OpenDSS import: equivalence with the shipped CSV feeders, the importer's decisions, errors, cache.

Equivalence (IEEE 13 and 123, from the shipped raw ``.dss``): the same buses, branches, loads,
total kW, capacitors, components and protection zones, with these tolerances:

* coordinates 1e-9 km (same numbers, same scaling); base kV 1e-5 relative (the folder keeps 6 digits);
* line lengths 1e-9 relative; r_pu / x_pu 1e-6 relative (matrices written with 10 significant digits);
* ratings 1e-9 relative; regulator taps 1e-9 when the published taps are given as an extra file.

What the DSS files do not define comes from a sidecar: ``settings.csv``, ``critical_loads.csv`` and
``depots.csv`` of the shipped folder (hand-added assumptions). The circuits define no fuse,
recloser or relay, so without a ``protection.csv`` in the sidecar the importer writes none and the
folder default (breaker on the first branch out of the source, fuses on lateral taps and
transformers) must give the shipped feeder's published devices (``protection="published"``);
with the shipped ``protection.csv`` in the sidecar (the added reclosers, load-break and SCADA
switches of operations v2) it must give the shipped feeder itself. The regulator taps of the
raw masters are those of OpenDSS's own RegControl solution; the shipped CSVs carry the published
taps, which the raw files give as a commented-out block (IEEE 13) and a second run script
(IEEE 123): the test redirects those lines (``tests/grid/data/*_published_taps.dss``).
"""

from __future__ import annotations

import pickle
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from marl_restore.grid import FeederFormatError, load_feeder
from marl_restore.grid.opendss import DssSource, import_dss, write_feeder_folder
from marl_restore.grid.opendss.tables import SIDECAR_FILES

pytest.importorskip("opendssdirect")

DATA = Path(__file__).resolve().parents[2] / "marl_restore" / "grid" / "data"
HERE = Path(__file__).resolve().parent / "data"
RAW = {
    "ieee13": dict(master=DATA / "ieee13/raw/IEEE13Nodeckt.dss"),
    "ieee123": dict(master=DATA / "ieee123/raw/IEEE123Switches.dss", buscoords=DATA / "ieee123/raw/BusCoords.dat"),
}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MARL_RESTORE_CACHE", str(tmp_path / "cache"))


def _sidecar(tmp_path: Path, name: str, protection: bool = False) -> Path:
    side = tmp_path / f"side_{name}"
    side.mkdir()
    for fn in ("settings.csv", "critical_loads.csv", "depots.csv") + (("protection.csv",) if protection else ()):
        shutil.copy(DATA / name / fn, side / fn)
    return side


def _imported(tmp_path, name, taps=True, protection=False):
    src = DssSource(redirects=(HERE / f"{name}_published_taps.dss",) if taps else (),
                    sidecar=_sidecar(tmp_path, name, protection), **RAW[name])
    return load_feeder(write_feeder_folder(src, tmp_path / f"imp_{name}"))


def _sections(f):
    t = f.topology
    out = {}
    for i, b in enumerate(f.buses):
        out.setdefault(int(t.bus_section[i]), set()).add(b.name.lower())
    return {frozenset(v) for v in out.values()}


@pytest.mark.parametrize("name", ["ieee13", "ieee123"])
@pytest.mark.parametrize("sidecar_protection", [False, True])
def test_import_matches_shipped_folder(tmp_path, name, sidecar_protection):
    if sidecar_protection:
        a, b = load_feeder(name), _imported(tmp_path, name, protection=True)
    else:
        a, b = load_feeder(name, protection="published"), _imported(tmp_path, name)
    assert (b.name, b.n_buses, b.n_branches, len(b.loads)) == (a.name, a.n_buses, a.n_branches, len(a.loads))
    assert b.total_load_kw == pytest.approx(a.total_load_kw, abs=1e-9)
    assert b.source_bus.lower() == a.source_bus.lower()
    bus_b = {x.name.lower(): x for x in b.buses}
    for x in a.buses:
        y = bus_b[x.name.lower()]
        assert (y.x_km, y.y_km) == pytest.approx((x.x_km, x.y_km), abs=1e-9)
        assert y.kv_ll == pytest.approx(x.kv_ll, rel=1e-5)
        assert (y.n_phases, y.is_source) == (x.n_phases, x.is_source)
    br_b = {x.name.lower(): x for x in b.branches}
    for x in a.branches:
        y = br_b[x.name.lower()]
        assert (y.kind, y.from_bus.lower(), y.to_bus.lower(), y.n_phases, y.normally_open, y.underground) == \
            (x.kind, x.from_bus.lower(), x.to_bus.lower(), x.n_phases, x.normally_open, x.underground), x.name
        assert y.length_km == pytest.approx(x.length_km, rel=1e-9, abs=1e-12)
        assert y.r_pu == pytest.approx(x.r_pu, rel=1e-6, abs=1e-9)
        assert y.x_pu == pytest.approx(x.x_pu, rel=1e-6, abs=1e-9)
        assert y.rating_kva == pytest.approx(x.rating_kva, rel=1e-9)
        assert y.tap_pu == pytest.approx(x.tap_pu, abs=1e-9)
        assert sorted(e.lower() for e in y.elements) == sorted(e.lower() for e in x.elements)
    ld_b = {x.name.lower(): x for x in b.loads}
    for x in a.loads:
        y = ld_b[x.name.lower()]
        assert (y.bus.lower(), y.kw, y.kvar, y.customers, y.critical, y.facility) == \
            (x.bus.lower(), x.kw, pytest.approx(x.kvar), x.customers, x.critical, x.facility)
    assert sorted((c.name.lower(), c.bus.lower(), c.kvar) for c in b.capacitors) == \
        sorted((c.name.lower(), c.bus.lower(), c.kvar) for c in a.capacitors)
    ca, cb = a.components, b.components
    comp_b = {n.lower(): i for i, n in enumerate(cb.names)}
    assert set(comp_b) == {n.lower() for n in ca.names}
    for i, n in enumerate(ca.names):
        j = comp_b[n.lower()]
        assert cb.cls[j] == ca.cls[i]
        np.testing.assert_allclose(cb.xy_km[j], ca.xy_km[i], atol=1e-9)
    assert {(d.branch.lower(), d.kind, d.remote) for d in b.protection} == \
        {(d.branch.lower(), d.kind, d.remote) for d in a.protection}
    assert _sections(a) == _sections(b)
    assert b.topology.switch_names == a.topology.switch_names
    assert b.depots == a.depots
    # the settings come from the sidecar, except the source voltage, which the circuit defines
    # (IEEE13Nodeckt.dss: pu=1.0001; the shipped folder holds 1.0) and the protection view
    assert replace(b.settings, source_v_pu=1.0, protection=a.settings.protection) == a.settings
    assert b.settings.source_v_pu == pytest.approx({"ieee13": 1.0001, "ieee123": 1.0}[name])


@pytest.mark.parametrize("name", ["ieee13", "ieee123"])
def test_regulator_taps_from_the_opendss_solution(tmp_path, name):
    """Without the published-taps lines the taps are OpenDSS's RegControl solution: within 3 steps of
    the published ones (ieee13: 9/6/9 against the published 10/8/11)."""
    a, b = load_feeder(name), _imported(tmp_path, name, taps=False)
    for x in (br for br in a.branches if br.kind == "regulator"):
        y = next(br for br in b.branches if br.name.lower() == x.name.lower())
        assert abs(y.tap_pu - x.tap_pu) <= 3 * 0.00625 + 1e-9
    assert any(abs(y.tap_pu - x.tap_pu) > 1e-6 for x, y in
               zip(sorted((br for br in a.branches if br.kind == "regulator"), key=lambda z: z.name.lower()),
                   sorted((br for br in b.branches if br.kind == "regulator"), key=lambda z: z.name.lower())))


def test_load_feeder_from_dss_file_uses_the_cache(tmp_path, monkeypatch):
    master = tmp_path / "ieee13"
    shutil.copytree(DATA / "ieee13" / "raw", master)
    f = load_feeder(master / "IEEE13Nodeckt.dss")
    assert f.n_buses == 16 and f.total_load_kw == pytest.approx(3466.0)
    folder = Path(f.folder)
    assert folder.parent == tmp_path / "cache" / "feeders" and (folder / "opendss.csv").is_file()
    stamp = (folder / "buses.csv").stat().st_mtime_ns
    assert load_feeder(str(master / "IEEE13Nodeckt.dss")) is f
    # editing a file the circuit reads re-imports into another folder
    lc = master / "IEEELineCodes.DSS"
    lc.write_bytes(lc.read_bytes() + b"\r\n! edited\r\n")
    g = load_feeder(master / "IEEE13Nodeckt.dss")
    assert Path(g.folder) != folder and (folder / "buses.csv").stat().st_mtime_ns == stamp


def test_ieee13_secondaries_and_names_as_spelled(tmp_path):
    f = load_feeder(DATA / "ieee13/raw/IEEE13Nodeckt.dss")
    # the 480 V side of XFM1 carries loads but no line: XFM1 stays a transformer branch
    assert any(b.kind == "transformer" and b.name == "XFM1" for b in f.branches)
    assert f.source_bus == "SourceBus" and "RG60" in f.bus_index
    assert f.settings.source_v_pu == pytest.approx(1.0001)


# ===================================================================== small synthetic circuits

HEAD = ("Clear\nNew Circuit.toy basekv=12.47 pu=1.0 phases=3 bus1=src\n"
        "New Linecode.ohd nphases=3 units=km r1=0.3 x1=0.6 r0=0.6 x0=1.8 c1=3.4 c0=1.6 normamps=300 emergamps=450\n"
        "New Linecode.lat nphases=1 units=km rmatrix=[0.9] xmatrix=[0.8] cmatrix=[3.0]\n"
        "New Linecode.tpx nphases=2 units=kft rmatrix=[0.41 0.12|0.12 0.41] xmatrix=[0.17 0.13|0.13 0.17] "
        "cmatrix=[3 -2.4|-2.4 3]\n")
COORDS = "src,0,0\na,1,0\nb,2,0\nc,2,1\nd,3,0\ne,1,1\nx1,2.1,1.1\ns1,2.2,1.2\nm,1.5,0\n"


def _write(tmp_path, body: str, coords: str = COORDS, tail: str = "") -> Path:
    (tmp_path / "xy.csv").write_text(coords)
    p = tmp_path / "toy.dss"
    p.write_text(HEAD + body + "Set VoltageBases=[12.47, 0.208]\nCalcVoltageBases\n" +
                 ("Buscoords xy.csv\n" if coords else "") + tail)
    return p


TOY = ("New Line.L1 bus1=src bus2=a linecode=ohd length=1\n"
       "New Line.L2 bus1=a bus2=b linecode=ohd length=1\n"
       "New Line.Lat bus1=b.2 bus2=c.2 linecode=lat length=0.5\n"
       "New Line.L3 bus1=b bus2=d linecode=ohd length=1\n"
       "New Line.Sw1 bus1=a bus2=e switch=yes r1=0.001 x1=0 length=0.001\n"
       "New Line.Tie bus1=e bus2=d switch=yes r1=0.001 x1=0 length=0.001 enabled=false\n"
       "New Transformer.T1 phases=1 windings=3 buses=[c.2 x1.1.0 x1.0.2] kvs=[7.2 0.12 0.12] kvas=[25 25 25] "
       "%Rs=[0.6 1.2 1.2] xhl=2.04 xht=2.04 xlt=1.36\n"
       "New Line.Tpx1 bus1=x1.1.2 bus2=s1.1.2 linecode=tpx length=0.1\n"
       "New Load.H1 bus1=s1.1.2 phases=2 kv=0.208 kw=20 kvar=5\n"
       "New Load.D bus1=d kv=12.47 kw=300 kvar=100\n"
       "New Load.E bus1=e kv=12.47 kw=100 kvar=30\n"
       "New Capacitor.C1 bus1=d kvar=150 kv=12.47\n")


def test_toy_circuit_decisions(tmp_path):
    f = load_feeder(_write(tmp_path, TOY))
    by = {b.name: b for b in f.branches}
    assert f.source_bus == "src" and set(f.tie_switches) == {"Tie"}
    assert by["Sw1"].kind == "switch" and not by["Sw1"].normally_open
    # the service transformer and its triplex collapse: H1 moves to the primary bus c, which gets
    # a service-transformer component
    assert "T1" not in by and "Tpx1" not in by and "s1" not in f.bus_index and "x1" not in f.bus_index
    h1 = next(ld for ld in f.loads if ld.name == "H1")
    assert h1.bus == "c" and h1.kw == 20.0
    assert "xfmr:c" in f.components.names
    # ratings from NormAmps (the folder keeps EmergAmps too)
    assert by["L1"].rating_kva == pytest.approx(3 * 12.47 / np.sqrt(3) * 300)
    # the 1-phase lateral: self impedance x 3 / n_phases on the 12.47 kV base
    z_base = 12.47 ** 2
    assert by["Lat"].r_pu == pytest.approx(0.9 * 0.5 * 3 / z_base, rel=1e-9)
    # sequence values of the 3-phase linecode
    assert by["L1"].r_pu == pytest.approx(0.3 / z_base, rel=1e-9) and by["L1"].x_pu == pytest.approx(0.6 / z_base)
    notes = (Path(f.folder) / "IMPORT.md").read_text()
    assert "1 service transformers" in notes and "collapsed" in notes


def test_toy_keep_secondaries(tmp_path):
    tables = import_dss(_write(tmp_path, TOY), keep_secondaries=True)
    names = {r["name"] for r in tables.rows("transformers.csv")}
    assert "T1" in names and any(r["name"] == "Tpx1" for r in tables.rows("lines.csv"))
    assert next(r for r in tables.rows("loads.csv") if r["name"] == "H1")["bus"] == "s1"


def test_toy_protection_and_switch_controls(tmp_path):
    tail = ("New Fuse.F1 monitoredobj=Line.Lat monitoredterm=1\n"
            "New Recloser.R1 monitoredobj=Line.L3 monitoredterm=1\n"
            "New SwtControl.S2 SwitchedObj=Line.L2 SwitchedTerm=1 Normal=closed\n")
    f = load_feeder(_write(tmp_path, TOY, tail=tail))
    kinds = {d.branch: d.kind for d in f.protection}
    assert kinds == {"Lat": "fuse", "L3": "recloser", "L1": "breaker"}  # + a breaker at the head
    assert next(b for b in f.branches if b.name == "L2").kind == "switch"


def test_series_reactor_is_a_line(tmp_path):
    body = TOY.replace("New Line.L1 bus1=src bus2=a", "New Reactor.X0 bus1=src bus2=m r=0 x=2.0 phases=3 normamps=400\n"
                                                      "New Line.L1 bus1=m bus2=a")
    f = load_feeder(_write(tmp_path, body))
    x0 = next(b for b in f.branches if b.name == "X0")
    assert x0.kind == "line" and x0.x_pu == pytest.approx(2.0 / 12.47 ** 2, rel=1e-9) and x0.elements == ("Reactor.X0",)


def test_missing_coordinates(tmp_path):
    p = _write(tmp_path, TOY, coords="")
    with pytest.raises(FeederFormatError, match="no bus has coordinates"):
        load_feeder(p)
    tables = import_dss(p, layout="tree")
    assert len(tables.rows("buses.csv")) == 6 and "tree layout" in " ".join(tables.notes)
    p2 = _write(tmp_path, TOY, coords=COORDS.replace("e,1,1\n", ""))
    f = load_feeder(p2)
    assert "placed at the mean of their neighbours" in (Path(f.folder) / "IMPORT.md").read_text()


# ===================================================================== errors

def _one_line(e: FeederFormatError) -> str:
    text = str(e)
    assert "\n" not in text
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is FeederFormatError and str(back) == text and (back.file, back.row) == (e.file, e.row)
    return text


def test_refuses_a_circuit_that_does_not_compile(tmp_path):
    p = _write(tmp_path, TOY.replace("linecode=lat", "linecode=nothere"))
    with pytest.raises(FeederFormatError) as exc:
        load_feeder(p)
    text = _one_line(exc.value)
    assert "toy.dss, row 8" in text and "OpenDSS could not compile" in text and 'LineCode object "nothere"' in text


def test_refuses_a_circuit_without_source(tmp_path):
    p = tmp_path / "nosrc.dss"
    p.write_text("Clear\nNew Line.L1 bus1=a bus2=b length=1\n")
    with pytest.raises(FeederFormatError) as exc:
        load_feeder(p)
    text = _one_line(exc.value)
    assert "nosrc.dss" in text and "circuit first" in text  # OpenDSS: "You Must Create a circuit first"


def test_refuses_a_loop(tmp_path):
    p = _write(tmp_path, TOY.replace("New Line.Tie bus1=e bus2=d switch=yes r1=0.001 x1=0 length=0.001 enabled=false",
                                     "New Line.Loop bus1=e bus2=d linecode=ohd length=1"))
    with pytest.raises(FeederFormatError) as exc:
        load_feeder(p)
    text = _one_line(exc.value)
    assert "toy.dss, row 11" in text and "Line.Loop: closes a loop" in text and "not radial" in text


def test_refuses_a_second_source(tmp_path):
    p = _write(tmp_path, TOY + "New Vsource.V2 bus1=d basekv=12.47\n")
    with pytest.raises(FeederFormatError, match="Vsource.V2: a second voltage source") as exc:
        load_feeder(p)
    _one_line(exc.value)


def test_cli_import_dss(tmp_path):
    from typer.testing import CliRunner

    from marl_restore.cli import app

    out = tmp_path / "my_feeder"
    r = CliRunner().invoke(app, ["import-dss", str(RAW["ieee123"]["master"]), "--out", str(out), "--buscoords",
                                 str(RAW["ieee123"]["buscoords"])])
    assert r.exit_code == 0, r.output
    assert "130 buses" in r.output and (out / "buses.csv").is_file() and (out / "IMPORT.md").is_file()
    assert load_feeder(out).n_buses == 130
    r = CliRunner().invoke(app, ["import-dss", str(RAW["ieee123"]["master"]), "--out", str(out)])
    assert r.exit_code == 2 and "exists" in r.output
    bad = _write(tmp_path, TOY.replace("linecode=lat", "linecode=nothere"))
    r = CliRunner().invoke(app, ["import-dss", str(bad), "--out", str(tmp_path / "bad")])
    assert r.exit_code == 2 and "LineCode object" in r.output and not (tmp_path / "bad").exists()


def test_sidecar_files_are_the_assumption_files():
    assert set(SIDECAR_FILES) == {"settings.csv", "critical_loads.csv", "depots.csv", "protection.csv"}
