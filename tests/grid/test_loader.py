"""grid.loader: each per-file reader on hand-written files, with the balanced equivalent checked by hand."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from marl_restore.grid import Branch, Bus, FeederFormatError, FeederSettings, load_feeder
from marl_restore.grid.feeder import S_BASE_KVA
from marl_restore.grid.loader import (UNDERGROUND_NF_PER_MI, _BusRef, default_territory_km, derive_protection,
                                      load_folder, read_buses, read_depots, read_linecodes, read_lines, read_loads,
                                      read_protection, read_settings, read_transformers, scale_buses)

MI_KM, KFT_KM, FT_KM = 1.609344, 0.3048, 0.0003048


def _write(folder: Path, **files: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / f"{name}.csv").write_text(text)
    return folder


def _refused(call, file, row, word):
    with pytest.raises(FeederFormatError) as ei:
        call()
    err = ei.value
    assert Path(err.file).name == file, str(err)
    assert err.row == row, str(err)
    assert word in err.problem, str(err)
    return err


# ------------------------------------------------------------------------------------ settings
def test_settings_absent_gives_defaults_named_after_the_folder(tmp_path):
    s = read_settings(_write(tmp_path / "my_feeder"))
    assert s == FeederSettings(name="my_feeder")


def test_settings_values_are_read(tmp_path):
    d = _write(tmp_path / "f", settings="key,value\nname, north \nterritory_across_km,8\npole_spacing_m,50\n"
                                        "road_spacing_km,0\ncustomers_per_kw,0.5\nline_ampacity_a,600\n")
    s = read_settings(d)
    assert s == FeederSettings("north", territory_across_km=8.0, pole_spacing_m=50.0, customers_per_kw=0.5,
                               line_ampacity_a=600.0, road_spacing_km=0.0)


@pytest.mark.parametrize("text,row,word", [
    ("key,value\npole_spacing_m,75\nspan_m,3\n", 2, "span_m"),
    ("key,value\npole_spacing_m,0\n", 1, "positive"),
    ("key,value\nterritory_across_km,-6\n", 1, "positive"),
    ("key,value\nroad_spacing_km,-1\n", 1, "positive"),
    ("key,value\npole_spacing_m,75\nPole_Spacing_m,80\n", 2, "duplicate"),
    ("key,value\npole_spacing_m,far\n", 1, "far"),
])
def test_settings_refused(tmp_path, text, row, word):
    d = _write(tmp_path / "f", settings=text)
    _refused(lambda: read_settings(d), "settings.csv", row, word)


# ------------------------------------------------------------------------------------ buses
BUSES = "bus,x,y,base_kv_ll,n_phases,is_source\nS,100,0,4.16,3,true\nA,300,50,4.16,3,false\nB,200,20,4.16,1,false\n"


def test_buses_are_read_in_their_own_coordinates(tmp_path):
    buses, source = read_buses(_write(tmp_path / "f", buses=BUSES))
    assert source == "S"
    assert [(b.name, b.x_km, b.y_km) for b in buses] == [("S", 100.0, 0.0), ("A", 300.0, 50.0), ("B", 200.0, 20.0)]
    assert [b.n_phases for b in buses] == [3, 3, 1] and [b.is_source for b in buses] == [True, False, False]
    assert all(b.kv_ll == 4.16 for b in buses)


def test_buses_scaled_so_the_longer_side_spans_the_territory(tmp_path):
    raw, _ = read_buses(_write(tmp_path / "f", buses=BUSES))
    buses = scale_buses(raw, 6.0)
    # x spans 200 units (the longer side) -> 6 km: 0.03 km per unit, origin at the minimum corner
    xy = {b.name: (b.x_km, b.y_km) for b in buses}
    assert xy["S"] == pytest.approx((0.0, 0.0))
    assert xy["A"] == pytest.approx((6.0, 1.5))
    assert xy["B"] == pytest.approx((3.0, 0.6))
    assert [b.kv_ll for b in buses] == [b.kv_ll for b in raw] and [b.name for b in buses] == ["S", "A", "B"]


def test_buses_taller_than_wide_and_a_single_bus(tmp_path):
    text = "bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,12.47,3,true\nA,1,-40,12.47,3,false\n"
    buses = scale_buses(read_buses(_write(tmp_path / "f", buses=text))[0], 10.0)
    assert (buses[0].x_km, buses[0].y_km) == pytest.approx((0.0, 10.0))
    assert (buses[1].x_km, buses[1].y_km) == pytest.approx((0.25, 0.0))
    one = "bus,x,y,base_kv_ll,n_phases,is_source\nS,5,7,12.47,3,true\n"
    buses = scale_buses(read_buses(_write(tmp_path / "g", buses=one))[0], 6.0)
    assert (buses[0].x_km, buses[0].y_km) == (0.0, 0.0)


def test_default_territory_from_the_line_length(tmp_path):
    # the side of a square with 0.12 km of line per km^2, at least 6 km
    assert default_territory_km(12.0) == pytest.approx(10.0)
    assert default_territory_km(48.0) == pytest.approx(20.0)
    assert default_territory_km(1.0) == 6.0 and default_territory_km(0.0) == 6.0
    f = load_folder(_lateral_folder(tmp_path))  # 4.5 km of line, no settings.csv: sqrt(4.5 / 0.12) = 6.12 km
    assert f.settings.territory_across_km == pytest.approx(math.sqrt(37.5))
    assert max(np.ptp(f.bus_xy_km[:, 0]), np.ptp(f.bus_xy_km[:, 1])) == pytest.approx(math.sqrt(37.5))


@pytest.mark.parametrize("body,row,word", [
    ("S,0,0,4.16,3,false\nA,1,0,4.16,3,false\n", None, "source"),
    ("S,0,0,4.16,3,true\nA,1,0,4.16,3,true\n", None, "source"),
    ("S,0,0,4.16,3,true\nA,1,0,0,3,false\n", 2, "base_kv_ll"),
    ("S,0,0,4.16,3,true\nA,1,0,4.16,4,false\n", 2, "n_phases"),
    ("S,0,0,4.16,3,true\ns,1,0,4.16,3,false\n", 2, "duplicate"),
    ("S,0,0,4.16,3,true\nA,1,0,4.16,3,maybe\n", 2, "is_source"),
])
def test_buses_refused(tmp_path, body, row, word):
    d = _write(tmp_path / "f", buses="bus,x,y,base_kv_ll,n_phases,is_source\n" + body)
    _refused(lambda: read_buses(d), "buses.csv", row, word)


# ------------------------------------------------------------------------------------ linecodes
LINECODES = ("name,nphases,length_unit,rmatrix_lower_ohm_per_length_unit,xmatrix_lower_ohm_per_length_unit,"
             "cmatrix_lower_nf_per_length_unit\n"
             "C3,3,mi,0.30|0.10 0.33|0.12 0.14 0.36,1.0|0.5 1.1|0.4 0.3 1.2,10|-2 11|-3 -1 12\n"
             "c1,1,kft,0.5,0.25,200\n"
             "c2,2,km,0.4|0.1 0.6,0.8|0.2 1.0,\n")


def _fortescue_z1(lower: list[list[float]]) -> float:
    """The (1, 1) entry of the sequence matrix A^-1 Z A (an independent route to the positive sequence)."""
    z = np.zeros((3, 3))
    for i, row in enumerate(lower):
        for j, v in enumerate(row):
            z[i, j] = z[j, i] = v
    a = np.exp(2j * np.pi / 3)
    A = np.array([[1, 1, 1], [1, a * a, a], [1, a, a * a]])
    return float(np.real((np.linalg.inv(A) @ z @ A)[1, 1]))


def test_linecodes_positive_sequence_by_hand(tmp_path):
    codes = read_linecodes(_write(tmp_path / "f", linecodes=LINECODES))
    assert set(codes) == {"c3", "c1", "c2"}  # lower-case names
    c3, c1, c2 = codes["c3"], codes["c1"], codes["c2"]
    # 3 phases: mean(self) - mean(mutual) = (0.30+0.33+0.36)/3 - (0.10+0.12+0.14)/3 = 0.33 - 0.12 = 0.21 ohm/mi
    assert c3.r1_ohm_per_km == pytest.approx(0.21 / MI_KM)
    assert c3.x1_ohm_per_km == pytest.approx((1.1 - 0.4) / MI_KM)  # 0.7 ohm/mi
    assert c3.r1_ohm_per_km * MI_KM == pytest.approx(_fortescue_z1([[0.30], [0.10, 0.33], [0.12, 0.14, 0.36]]))
    assert c3.x1_ohm_per_km * MI_KM == pytest.approx(_fortescue_z1([[1.0], [0.5, 1.1], [0.4, 0.3, 1.2]]))
    assert c3.c_nf_per_mi == pytest.approx(11.0)  # mean self capacitance, already per mile
    # 1 phase per kft: the self impedance; 200 nF/kft = 200 / 0.3048 * 1.609344 nF/mi
    assert c1.r1_ohm_per_km == pytest.approx(0.5 / KFT_KM) and c1.x1_ohm_per_km == pytest.approx(0.25 / KFT_KM)
    assert c1.c_nf_per_mi == pytest.approx(1056.0)
    # 2 phases per km: the mean self impedance; no capacitance given -> 0
    assert (c2.r1_ohm_per_km, c2.x1_ohm_per_km, c2.c_nf_per_mi) == pytest.approx((0.5, 0.9, 0.0))


def test_linecodes_absent_is_empty(tmp_path):
    assert read_linecodes(_write(tmp_path / "f")) == {}


@pytest.mark.parametrize("r,unit,word", [("0.3|0.1", "mi", "rmatrix"), ("0.3|0.1 x", "mi", "rmatrix"),
                                         ("0.3", "furlong", "length_unit")])
def test_linecodes_refused(tmp_path, r, unit, word):
    text = ("name,nphases,length_unit,rmatrix_lower_ohm_per_length_unit,xmatrix_lower_ohm_per_length_unit\n"
            f"ok,1,mi,0.3,0.6\nbad,2,{unit},{r},0.6\n")
    d = _write(tmp_path / "f", linecodes=text)
    _refused(lambda: read_linecodes(d), "linecodes.csv", 2, word)


# ------------------------------------------------------------------------------------ lines
LINE_BUSES = ("bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,4.16,3,true\nA,1,0,4.16,3,false\n"
              "B,2,0,4.16,1,false\nU,1,1,4.16,3,false\nV,1,2,4.16,3,false\n")
LINE_HEAD = ("name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
             "r1_ohm_per_length_unit,x1_ohm_per_length_unit,ampacity_a\n")


def _lines(tmp_path, rows: str, codes=LINECODES, settings=FeederSettings("f"), max_km=1000.0):
    d = _write(tmp_path / "f", buses=LINE_BUSES, linecodes=codes, lines=LINE_HEAD + rows)
    buses, _ = read_buses(d)
    return read_lines(d, _BusRef(buses), read_linecodes(d), settings, max_km)


def test_lines_units_linecodes_and_ampacity(tmp_path):
    lines = _lines(tmp_path, "L1,S,A,3,1000,ft,c3,false,false,,,\n"
                             "L2,a,b,1,0.5,mi,,false,false,0.8,1.6,200\n"
                             "SW,A,U,3,0,none,,true,true,,,\n"
                             "UG,U,V,3,1,kft,C1,false,false,,,\n")
    assert set(lines) == {"l1", "l2", "sw", "ug"}
    l1, l2, sw, ug = lines["l1"], lines["l2"], lines["sw"], lines["ug"]
    assert l1.length_km == pytest.approx(1000 * FT_KM)
    assert l1.r_ohm_per_km == pytest.approx(0.21 / MI_KM) and l1.x_ohm_per_km == pytest.approx(0.7 / MI_KM)
    assert l1.ampacity_a == 400.0 and not l1.underground and not l1.is_switch
    # no linecode: the row's own positive-sequence impedance per length unit; bus names are case-insensitive
    assert (l2.from_bus.name, l2.to_bus.name) == ("A", "B")
    assert l2.length_km == pytest.approx(0.5 * MI_KM)
    assert l2.r_ohm_per_km == pytest.approx(0.8 / MI_KM) and l2.x_ohm_per_km == pytest.approx(1.6 / MI_KM)
    assert l2.ampacity_a == 200.0 and l2.n_phases == 1
    assert sw.is_switch and sw.normally_open and sw.length_km == 0.0 and (sw.r_ohm_per_km, sw.x_ohm_per_km) == (0, 0)
    assert ug.underground and ug.length_km == pytest.approx(KFT_KM)  # 1056 nF/mi: a cable


def test_underground_threshold_is_strictly_above(tmp_path):
    codes = ("name,nphases,length_unit,rmatrix_lower_ohm_per_length_unit,xmatrix_lower_ohm_per_length_unit,"
             f"cmatrix_lower_nf_per_length_unit\nat,1,mi,0.3,0.6,{UNDERGROUND_NF_PER_MI}\n"
             f"above,1,mi,0.3,0.6,{UNDERGROUND_NF_PER_MI + 0.5}\n"
             f"below_km,1,km,0.3,0.6,{UNDERGROUND_NF_PER_MI / MI_KM + 0.1}\n")
    lines = _lines(tmp_path, "L1,S,A,3,1,km,at,false,false,,,\nL2,A,U,3,1,km,above,false,false,,,\n"
                             "L3,U,V,3,1,km,below_km,false,false,,,\nSW,A,B,1,1,km,above,true,false,,,\n",
                   codes=codes)
    assert not lines["l1"].underground          # 100 nF/mi exactly: overhead
    assert lines["l2"].underground              # 100.5 nF/mi: cable
    assert lines["l3"].underground              # 62.2 nF/km = 100.16 nF/mi
    assert not lines["sw"].underground          # a switch is never a cable section


def test_lines_ampacity_default_from_settings(tmp_path):
    lines = _lines(tmp_path, "L1,S,A,3,1,km,,false,false,0.3,0.4,\n",
                   settings=FeederSettings("f", line_ampacity_a=250.0))
    assert lines["l1"].ampacity_a == 250.0


@pytest.mark.parametrize("row,word", [
    ("L9,S,Z,3,1,km,,false,false,0.3,0.4,", "'Z'"),
    ("L9,S,A,3,1,km,mtx999,false,false,,,", "mtx999"),
    ("L9,S,A,3,-1,km,,false,false,0.3,0.4,", "length"),
    ("L9,S,A,3,2000,km,,false,false,0.3,0.4,", "1000"),
    ("L9,S,A,3,1,parsec,,false,false,0.3,0.4,", "length_unit"),
    ("L9,S,A,5,1,km,,false,false,0.3,0.4,", "phases"),
    ("l1,S,A,3,1,km,,false,false,0.3,0.4,", "duplicate"),
])
def test_lines_refused(tmp_path, row, word):
    _refused(lambda: _lines(tmp_path, "L1,S,A,3,1,km,,false,false,0.3,0.4,\n" + row + "\n"), "lines.csv", 2, word)


# ------------------------------------------------------------------------------------ branches (balanced equivalent)
def _lateral_folder(tmp_path) -> Path:
    return _write(
        tmp_path / "lat",
        buses="bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,12.47,3,true\nA,1,0,12.47,3,false\n"
              "B,2,0,12.47,1,false\nC,1,1,12.47,2,false\n",
        lines="name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
              "r1_ohm_per_length_unit,x1_ohm_per_length_unit\n"
              "LSA,S,A,3,2,km,,false,false,0.3,0.6\nLAB,A,B,1,1,km,,false,false,0.5,0.4\n"
              "LAC,A,C,2,1.5,km,,false,false,0.2,0.1\n",
        branches="element,element_type,from_bus,to_bus,phases,normally_open\n"
                 "Line.LSA,line,S,A,3,false\nLine.LAB,line,A,B,1,false\nLine.LAC,line,A,C,2,false\n",
        loads="name,bus,kw,kvar\nLB,B,100,0\nLC,C,50,10\n")


def test_line_impedance_per_unit_with_the_lateral_scaling(tmp_path):
    f = load_folder(_lateral_folder(tmp_path))
    z_base = 12.47 ** 2 * 1000.0 / S_BASE_KVA  # 155.5009 ohm on 1000 kVA
    br = {b.name: b for b in f.branches}
    assert (br["LSA"].r_pu, br["LSA"].x_pu) == pytest.approx((0.3 * 2 / z_base, 0.6 * 2 / z_base))   # x 3/3
    assert (br["LAB"].r_pu, br["LAB"].x_pu) == pytest.approx((0.5 * 3 / z_base, 0.4 * 3 / z_base))   # x 3/1
    assert (br["LAC"].r_pu, br["LAC"].x_pu) == pytest.approx((0.3 * 1.5 / z_base, 0.15 * 1.5 / z_base))  # x 3/2
    # the 1-phase lateral has the relative drop of the real single-phase circuit: r_self P / V_phase^2
    p_kw, v_ph_kv = 100.0, 12.47 / math.sqrt(3)
    assert br["LAB"].r_pu * p_kw / S_BASE_KVA == pytest.approx(0.5 * (p_kw * 1e3) / (v_ph_kv * 1e3) ** 2)
    # rating: n_phases * phase kV * ampacity (400 A default)
    assert br["LSA"].rating_kva == pytest.approx(3 * v_ph_kv * 400.0)
    assert br["LAB"].rating_kva == pytest.approx(v_ph_kv * 400.0)
    assert [b.length_km for b in f.branches] == pytest.approx([2.0, 1.0, 1.5])
    assert all(b.tap_pu == 1.0 for b in f.branches)
    assert br["LAB"].elements == ("Line.LAB",)


def test_default_protection_on_the_lateral_folder(tmp_path):
    f = load_folder(_lateral_folder(tmp_path))
    assert {(d.name, d.branch, d.kind) for d in f.protection} == {
        ("CB1", "LSA", "breaker"), ("F_LAB", "LAB", "fuse"), ("F_LAC", "LAC", "fuse")}


BANK_FILES = dict(
    buses="bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,4.16,3,true\nR,1,0,4.16,3,false\nT,2,0,0.48,3,false\n",
    lines="name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open\n",
    transformers="name,is_regulator,bus1,bus2,kv1,kv2,kva1,pct_r1,pct_r2,xhl_pct\n"
                 "Reg1,true,S,R,2.4,2.4,1666,0.005,0.005,0.01\nReg2,true,S,R,2.4,2.4,1666,0.005,0.005,0.01\n"
                 "Reg3,true,S,R,2.4,2.4,1666,0.005,0.005,0.01\nXT,false,R,T,4.16,0.48,500,0.55,0.55,2.04\n",
    regulators="name,transformer,published_tap_pu\nr1,Reg1,1.0625\nr2,reg2,1.05\nr3,Reg3,1.06875\n",
    branches="element,element_type,from_bus,to_bus,phases,normally_open,bank\n"
             "Transformer.Reg1,regulator,S,R,1,false,reg1\nTransformer.Reg2,regulator,S,R,1,false,REG1\n"
             "Transformer.Reg3,regulator,S,R,1,false,reg1\nTransformer.XT,transformer,R,T,3,false,\n",
    loads="name,bus,kw,kvar\nLT,T,300,100\n",
)


def test_transformer_records_with_regulator_taps(tmp_path):
    d = _write(tmp_path / "bank", **BANK_FILES)
    buses, _ = read_buses(d)
    xf = read_transformers(d, _BusRef(buses))
    assert set(xf) == {"reg1", "reg2", "reg3", "xt"}
    assert [xf[k].tap_pu for k in ("reg1", "reg2", "reg3", "xt")] == [1.0625, 1.05, 1.06875, 1.0]
    assert xf["xt"].r_pct == pytest.approx(1.1) and xf["xt"].x_pct == 2.04 and xf["xt"].kva == 500.0
    assert xf["reg2"].is_regulator and not xf["xt"].is_regulator and xf["xt"].row == 4


def test_transformer_banks_collapse_into_one_branch(tmp_path):
    f = load_folder(_write(tmp_path / "bank", **BANK_FILES))
    assert [b.name for b in f.branches] == ["reg1", "XT"]
    reg, xt = f.branches
    assert reg.kind == "regulator" and (reg.from_bus, reg.to_bus) == ("S", "R")
    assert reg.elements == ("Transformer.Reg1", "Transformer.Reg2", "Transformer.Reg3")
    assert reg.tap_pu == pytest.approx((1.0625 + 1.05 + 1.06875) / 3)
    assert reg.rating_kva == pytest.approx(3 * 1666.0) and reg.n_phases == 3
    # %z on the summed unit kVA, rescaled to 1000 kVA: 0.01 % * 1000 / 4998
    assert reg.r_pu == pytest.approx(0.0001 * 1000.0 / 4998.0) and reg.x_pu == pytest.approx(0.0001 * 1000.0 / 4998.0)
    assert xt.kind == "transformer" and xt.tap_pu == 1.0 and xt.rating_kva == 500.0
    assert (xt.r_pu, xt.x_pu) == pytest.approx((0.011 * 2.0, 0.0204 * 2.0))
    assert xt.length_km == 0.0 and not xt.underground


def test_bank_members_must_share_buses(tmp_path):
    files = dict(BANK_FILES)
    files["buses"] += "Q,1,1,4.16,3,false\n"
    files["transformers"] = files["transformers"].replace("Reg3,true,S,R", "Reg3,true,S,Q")
    files["branches"] = files["branches"].replace("Transformer.Reg3,regulator,S,R", "Transformer.Reg3,regulator,S,Q")
    _refused(lambda: load_folder(_write(tmp_path / "bank", **files)), "branches.csv", 3, "bank")


def test_regulator_for_an_unknown_transformer(tmp_path):
    files = dict(BANK_FILES, regulators="name,transformer,published_tap_pu\nr1,Reg1,1.0625\nr9,Reg9,1.0\n")
    _refused(lambda: load_folder(_write(tmp_path / "bank", **files)), "regulators.csv", 2, "Reg9")


def test_branch_kind_must_match_its_element(tmp_path):
    files = dict(BANK_FILES)
    files["branches"] = files["branches"].replace("Transformer.XT,transformer", "Transformer.XT,regulator")
    _refused(lambda: load_folder(_write(tmp_path / "bank", **files)), "branches.csv", 4, "is_regulator")


# ------------------------------------------------------------------------------------ protection
def _b(name, kind, fb, tb, nph=3):
    return Branch(name, kind, fb, tb, nph)


def test_derive_protection_default_scheme():
    buses = {n: Bus(n, 0.0, 0.0, 4.16, p) for n, p in [("S", 3), ("A", 3), ("B", 1), ("C", 3), ("D", 3), ("E", 3),
                                                         ("F", 3)]}
    branches = [_b("SW0", "switch", "S", "F"), _b("L1", "line", "S", "A"), _b("L2", "line", "A", "B", 1),
                _b("L3", "line", "A", "C"), _b("T1", "transformer", "C", "D"), _b("T0", "transformer", "S", "E"),
                _b("L4", "line", "S", "F")]
    got = [(d.name, d.branch, d.kind) for d in derive_protection(branches, buses, "S")]
    # the breaker on the first non-switch branch out of the source; fuses on lateral taps and on
    # transformers away from the source; nothing on switches, full-phase lines or later source branches
    assert got == [("CB1", "L1", "breaker"), ("F_L2", "L2", "fuse"), ("F_T1", "T1", "fuse")]


def test_derive_protection_needs_a_branch_out_of_the_source():
    buses = {n: Bus(n, 0.0, 0.0, 4.16, 3) for n in "SAB"}
    with pytest.raises(FeederFormatError, match="source"):
        derive_protection([_b("L1", "line", "A", "B"), _b("SW", "switch", "S", "A")], buses, "S")


PROT_BUSES = ("bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,4.16,3,true\nA,1,0,4.16,3,false\n"
              "B,2,0,4.16,3,false\n")


def _prot_folder(tmp_path, protection: str | None) -> Path:
    files = dict(buses=PROT_BUSES,
                 lines="name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
                       "r1_ohm_per_length_unit,x1_ohm_per_length_unit\n"
                       "L1,S,A,3,1,km,,false,false,0.3,0.4\nSW1,A,B,3,0,none,,true,false,,\n",
                 branches="element,element_type,from_bus,to_bus,phases,normally_open\n"
                          "Line.L1,line,S,A,3,false\nLine.SW1,switch,A,B,3,false\n",
                 loads="name,bus,kw,kvar\nLB,B,10,1\n")
    if protection is not None:
        files["protection"] = "device,branch,kind\n" + protection
    return _write(tmp_path / "prot", **files)


def test_protection_file_resolves_element_names(tmp_path):
    f = load_folder(_prot_folder(tmp_path, "BRK,Line.L1,breaker\n"))
    assert [(d.name, d.branch, d.kind) for d in f.protection] == [("BRK", "L1", "breaker")]
    f2 = load_folder(_prot_folder(tmp_path / "2", None))
    assert [(d.name, d.branch, d.kind) for d in f2.protection] == [("CB1", "L1", "breaker")]


@pytest.mark.parametrize("rows,row,word", [
    ("BRK,L1,breaker\nX,SW1,fuse\n", 2, "switch"),
    ("BRK,L1,breaker\nF1,l1,fuse\n", 2, "L1"),
    ("F1,L1,fuse\n", None, "breaker"),
    ("BRK,L9,breaker\n", 1, "L9"),
    ("BRK,L1,relay\n", 1, "relay"),
])
def test_protection_refused(tmp_path, rows, row, word):
    d = _prot_folder(tmp_path, rows)
    _refused(lambda: load_folder(d), "protection.csv", row, word)


def test_read_protection_directly(tmp_path):
    d = _prot_folder(tmp_path, "BRK,L1,recloser\n")
    f = load_folder(_prot_folder(tmp_path / "ok", "BRK,L1,breaker\n"))
    _refused(lambda: read_protection(d, f.branches, f.buses, f.source_bus), "protection.csv", None, "breaker")


# ------------------------------------------------------------------------------------ loads and depots
def _loads(tmp_path, loads: str, critical: str | None = None, settings=FeederSettings("f", customers_per_kw=0.25)):
    files = dict(buses=PROT_BUSES, loads=loads)
    if critical is not None:
        files["critical_loads"] = critical
    d = _write(tmp_path / "ld", **files)
    buses, _ = read_buses(d)
    return read_loads(d, _BusRef(buses), settings, 1e6)


def test_loads_customers_and_critical_tags(tmp_path):
    loads = _loads(tmp_path, "name,bus,kw,kvar,customers\nBig,a,100,30,\nTiny,B,1,0,\nGiven,B,40,10,7\nZero,B,0,0,\n",
                   "load,facility\nbig,clinic\n")
    assert [(ld.name, ld.bus, ld.kw, ld.kvar) for ld in loads] == [
        ("Big", "A", 100.0, 30.0), ("Tiny", "B", 1.0, 0.0), ("Given", "B", 40.0, 10.0), ("Zero", "B", 0.0, 0.0)]
    assert [ld.customers for ld in loads] == [25, 1, 7, 1]  # round(kw * 0.25), at least one
    assert [(ld.critical, ld.facility) for ld in loads] == [(True, "clinic"), (False, ""), (False, ""), (False, "")]
    no_col = _loads(tmp_path / "2", "name,bus,kw,kvar\nL,A,10,0\n")
    assert no_col[0].customers == 2  # round(2.5) = 2 (the customers column is optional)


@pytest.mark.parametrize("loads,critical,file,row,word", [
    ("name,bus,kw,kvar\nL,A,-1,0\n", None, "loads.csv", 1, "kw"),
    ("name,bus,kw,kvar\nL,A,1,-2e6\n", None, "loads.csv", 1, "kvar"),
    ("name,bus,kw,kvar\nL,A,1,0\nM,Q,1,0\n", None, "loads.csv", 2, "'Q'"),
    ("name,bus,kw,kvar\nL,A,1,0\n", "load,facility\nL,clinic\nM,school\n", "critical_loads.csv", 2, "'M'"),
    ("name,bus,kw,kvar\nL,A,1,0\n", "load,facility\nL,\n", "critical_loads.csv", 1, "facility"),
])
def test_loads_refused(tmp_path, loads, critical, file, row, word):
    _refused(lambda: _loads(tmp_path, loads, critical), file, row, word)


def test_depots_default_around_the_feeder(tmp_path):
    buses = (Bus("S", 1.0, 2.0, 4.16, 3), Bus("A", 5.0, 4.0, 4.16, 3))
    got = [(d.name, d.x_km, d.y_km) for d in read_depots(_write(tmp_path / "f"), buses, 12.0)]
    assert got == [("D1", pytest.approx(0.2), 3.0), ("D2", pytest.approx(5.8), 3.0), ("D3", 3.0, pytest.approx(1.2))]


def test_depots_from_file_and_offset_bound(tmp_path):
    buses = (Bus("S", 0.0, 0.0, 4.16, 3), Bus("A", 6.0, 3.0, 4.16, 3))
    d = _write(tmp_path / "f", depots="name,x_km,y_km\nD1,-1,1\nD2,7.5,3\n")
    assert [(x.name, x.x_km, x.y_km) for x in read_depots(d, buses, 2.0)] == [("D1", -1.0, 1.0), ("D2", 7.5, 3.0)]
    _refused(lambda: read_depots(d, buses, 1.2), "depots.csv", 2, "'D2'")
    empty = _write(tmp_path / "g", depots="name,x_km,y_km\n")
    _refused(lambda: read_depots(empty, buses, 2.0), "depots.csv", None, "depot")


# ------------------------------------------------------------------------------------ load_feeder
def test_load_feeder_caches_by_folder_and_passes_feeders_through(tmp_path):
    d = _lateral_folder(tmp_path)
    f = load_feeder(d)
    assert load_feeder(str(d)) is f and load_feeder(f) is f
    assert f.name == "lat" and f.folder == str(d.resolve()) and f.source_bus == "S"
    assert load_feeder("IEEE13") is load_feeder("ieee13")
