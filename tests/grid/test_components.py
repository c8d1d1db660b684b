"""grid.components: the component list of a hand-built feeder, pole counts and the class table."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from marl_restore.grid import CLASS_NAMES, CLASS_TABLE, load_feeder
from marl_restore.grid.components import CLASS_INDEX, build_components
from marl_restore.grid.loader import UNDERGROUND_NF_PER_MI

MI_KM = 1.609344

# S (69 kV) -XF- H -L1 (200 m)- A -L2 (10 m)- B -SW- C ;  A -UG (300 m cable)- U ;  H -XP- P (0.48 kV)
FILES = {
    "buses.csv": "bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,69,3,true\nH,0,1,4.16,3,false\n"
                 "A,1,1,4.16,3,false\nB,2,1,4.16,3,false\nC,3,1,4.16,3,false\nU,1,2,4.16,3,false\n"
                 "P,0,2,0.48,3,false\n",
    "linecodes.csv": "name,nphases,length_unit,rmatrix_lower_ohm_per_length_unit,xmatrix_lower_ohm_per_length_unit,"
                     "cmatrix_lower_nf_per_length_unit\n"
                     "oh,3,km,0.3|0.1 0.3|0.1 0.1 0.3,0.6|0.2 0.6|0.2 0.2 0.6,9|0 9|0 0 9\n"
                     "cab,3,km,0.3|0.1 0.3|0.1 0.1 0.3,0.2|0.05 0.2|0.05 0.05 0.2,200|0 200|0 0 200\n",
    "lines.csv": "name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open\n"
                 "L1,H,A,3,200,m,oh,false,false\nL2,A,B,3,10,m,oh,false,false\nUG,A,U,3,300,m,cab,false,false\n"
                 "SW,B,C,3,0,none,,true,false\n",
    "transformers.csv": "name,is_regulator,bus1,bus2,kv1,kv2,kva1,pct_r1,pct_r2,xhl_pct\n"
                        "XF,false,S,H,69,4.16,5000,0.5,0.5,8\nXP,false,H,P,4.16,0.48,500,0.5,0.5,2\n",
    "branches.csv": "element,element_type,from_bus,to_bus,phases,normally_open\n"
                    "Transformer.XF,transformer,S,H,3,false\nLine.L1,line,H,A,3,false\nLine.L2,line,A,B,3,false\n"
                    "Line.UG,line,A,U,3,false\nLine.SW,switch,B,C,3,false\nTransformer.XP,transformer,H,P,3,false\n",
    "loads.csv": "name,bus,kw,kvar\nLA1,A,100,10\nLA2,A,50,5\nLU,U,50,5\nLB,B,0,0\nLC,C,20,2\nLP,P,30,3\n",
    "settings.csv": "key,value\nterritory_across_km,3\n",
}

EXPECTED = [  # (name, class, branch, bus)
    ("pole:L1:1", "pole", "L1", "A"), ("pole:L1:2", "pole", "L1", "A"), ("pole:L1:3", "pole", "L1", "A"),
    ("pole:L2:1", "pole", "L2", "B"),
    ("xfmr:XF", "substation_transformer", "XF", "H"),   # 69 kV primary: a substation transformer
    ("ug:UG", "underground", "UG", "U"),
    ("xfmr:XP", "transformer_pad", "XP", "P"),          # a 4.16 kV feeder transformer: pad-mounted
    ("xfmr:A", "transformer_pole", None, "A"),           # one per load bus (A has two loads)
    ("xfmr:U", "transformer_pad", None, "U"),            # behind a cable: pad-mounted
    ("xfmr:C", "transformer_pole", None, "C"),           # B (0 kW) and P (fed by XP) get none
    ("switch:SW", "switch", "SW", "C"),
]


def _feeder(tmp_path: Path, pole_spacing_m: float | None = None):
    d = tmp_path / "comp"
    d.mkdir(parents=True)
    for name, text in FILES.items():
        (d / name).write_text(text)
    if pole_spacing_m is not None:
        (d / "settings.csv").write_text(f"key,value\nterritory_across_km,3\npole_spacing_m,{pole_spacing_m}\n")
    return load_feeder(d)


def test_components_of_the_hand_feeder(tmp_path):
    f = _feeder(tmp_path)
    c = f.components
    assert list(c.names) == [e[0] for e in EXPECTED]
    assert [CLASS_NAMES[k] for k in c.cls] == [e[1] for e in EXPECTED]
    assert [f.branches[b].name if b >= 0 else None for b in c.branch] == [e[2] for e in EXPECTED]
    assert [f.buses[b].name for b in c.bus] == [e[3] for e in EXPECTED]
    assert c.n == len(EXPECTED) and c.xy_km.shape == (len(EXPECTED), 2)
    assert c.count_by_class() == {"pole": 4, "underground": 1, "transformer_pole": 2, "transformer_pad": 2,
                                  "substation_transformer": 1, "regulator": 0, "switch": 1}
    assert c.count_by_class(np.array([n.startswith("pole") for n in c.names]))["pole"] == 4
    assert c.count_by_class(np.zeros(c.n, bool)) == dict.fromkeys(CLASS_NAMES, 0)


def test_pole_count_follows_length_over_spacing(tmp_path):
    # 200 m / 75 m = 2.67 -> 3 poles; 10 m -> at least 1; with 50 m spacing 200 m -> 4
    assert _feeder(tmp_path / "a").components.count_by_class()["pole"] == 3 + 1
    names = _feeder(tmp_path / "b", pole_spacing_m=50).components.names
    assert [n for n in names if n.startswith("pole:")] == ["pole:L1:1", "pole:L1:2", "pole:L1:3", "pole:L1:4",
                                                            "pole:L2:1"]
    names = _feeder(tmp_path / "c", pole_spacing_m=20).components.names   # 200/20 = 10; 10/20 = 0.5 -> at least 1
    assert sum(n.startswith("pole:L1:") for n in names) == 10 and sum(n.startswith("pole:L2:") for n in names) == 1


@pytest.mark.parametrize("c_nf_per_km,cable", [(UNDERGROUND_NF_PER_MI / MI_KM, False),
                                                (UNDERGROUND_NF_PER_MI / MI_KM * 1.01, True), (9.0, False)])
def test_underground_detection_threshold(tmp_path, c_nf_per_km, cable):
    """A line is a cable above 100 nF/mi of shunt capacitance: one ``ug`` section, no poles, pad transformer."""
    files = dict(FILES)
    files["linecodes.csv"] = FILES["linecodes.csv"].replace("200|0 200|0 0 200", "|".join(
        [f"{c_nf_per_km!r}", f"0 {c_nf_per_km!r}", f"0 0 {c_nf_per_km!r}"]))
    d = tmp_path / "ug"
    d.mkdir()
    for name, text in files.items():
        (d / name).write_text(text)
    f = load_feeder(d)
    names = f.components.names
    assert f.branches[f.branch_index["UG"]].underground is cable
    assert ("ug:UG" in names) is cable
    assert sum(n.startswith("pole:UG:") for n in names) == (0 if cable else 4)  # 300 m / 75 m
    cls = CLASS_NAMES[f.components.cls[names.index("xfmr:U")]]
    assert cls == ("transformer_pad" if cable else "transformer_pole")


def test_poles_are_spread_evenly_along_their_line(tmp_path):
    f = _feeder(tmp_path)
    c, xy = f.components, f.bus_xy_km
    a, b = xy[f.bus_index["H"]], xy[f.bus_index["A"]]
    for m in range(3):
        np.testing.assert_allclose(c.xy_km[m], a + (m + 0.5) / 3 * (b - a))
    mid = 0.5 * (xy[f.bus_index["A"]] + xy[f.bus_index["U"]])
    np.testing.assert_allclose(c.xy_km[c.names.index("ug:UG")], mid)
    np.testing.assert_allclose(c.xy_km[c.names.index("xfmr:C")], xy[f.bus_index["C"]] + 0.03)


@pytest.mark.parametrize("name", ["ieee13", "ieee123"])
def test_pole_counts_of_the_builtin_feeders(name):
    f = load_feeder(name)
    names = f.components.names
    spacing_km = f.settings.pole_spacing_m / 1000.0
    overhead = [b for b in f.branches if b.kind == "line" and not b.underground]
    for br in overhead:
        n = sum(nm.startswith(f"pole:{br.name}:") for nm in names)
        assert n == max(1, round(br.length_km / spacing_km)), br.name
    # in total about one pole per spacing: rounding moves each line by at most half a pole (plus the short ones)
    total_km = sum(b.length_km for b in overhead)
    n_poles = f.components.count_by_class()["pole"]
    n_short = sum(b.length_km < 0.5 * spacing_km for b in overhead)
    assert abs(n_poles - total_km / spacing_km) <= 0.5 * len(overhead) + n_short
    assert not any(nm.startswith("pole:") and f.branches[f.components.branch[i]].underground
                   for i, nm in enumerate(names))


def test_params_follow_the_class_of_each_component(tmp_path):
    c = _feeder(tmp_path).components
    p = c.params()
    assert set(p) == {"wind_v50_mps", "wind_beta", "flood_d50_m", "flood_beta", "repair_mu", "repair_sigma",
                      "repair_mean_h"}
    for i in range(c.n):
        k = c.class_of(i)
        assert p["wind_v50_mps"][i] == k.wind_v50_mps
        assert p["repair_mu"][i] == pytest.approx(math.log(k.repair_median_h))
    assert np.isinf(p["wind_v50_mps"][c.names.index("ug:UG")])  # buried cable: wind immune


def test_build_components_is_deterministic(tmp_path):
    f = _feeder(tmp_path)
    again = build_components(f)
    assert again.names == f.components.names
    np.testing.assert_array_equal(again.xy_km, f.components.xy_km)


# ------------------------------------------------------------------------------------ class table
def test_class_table_sanity():
    assert CLASS_NAMES == tuple(c.name for c in CLASS_TABLE) and len(set(CLASS_NAMES)) == len(CLASS_NAMES)
    assert set(CLASS_NAMES) == {"pole", "underground", "transformer_pole", "transformer_pad",
                                "substation_transformer", "regulator", "switch"}
    assert all(CLASS_INDEX[c.name] == i for i, c in enumerate(CLASS_TABLE))
    for c in CLASS_TABLE:
        assert c.wind_v50_mps > 0 and 0 < c.wind_beta <= 1.0, c.name
        assert c.flood_d50_m > 0 and 0 < c.flood_beta <= 1.0, c.name
        assert 0 < c.repair_median_h <= 72 and 0 < c.repair_sigma < 1.0, c.name
    # wind only threatens what stands in it: the cable is immune, a pole fails before the gear it carries
    k = {c.name: c for c in CLASS_TABLE}
    assert math.isinf(k["underground"].wind_v50_mps)
    assert k["pole"].wind_v50_mps <= k["transformer_pole"].wind_v50_mps <= k["transformer_pad"].wind_v50_mps
    # ground-level gear floods before pole tops
    assert k["transformer_pad"].flood_d50_m < k["transformer_pole"].flood_d50_m
    assert k["substation_transformer"].repair_median_h == max(c.repair_median_h for c in CLASS_TABLE)


def test_repair_prior_moments_by_hand_and_by_sampling():
    pole = CLASS_TABLE[CLASS_INDEX["pole"]]
    assert pole.repair_mu == pytest.approx(math.log(8.5))
    assert pole.repair_mean_h == pytest.approx(8.5 * math.exp(0.35 ** 2 / 2))  # 9.037 h
    rng = np.random.default_rng(7)
    for c in CLASS_TABLE:
        x = rng.lognormal(c.repair_mu, c.repair_sigma, 200_000)
        assert np.median(x) == pytest.approx(c.repair_median_h, rel=0.01), c.name
        assert x.mean() == pytest.approx(c.repair_mean_h, rel=0.01), c.name
