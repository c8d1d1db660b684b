"""Statistics of evaluation results: IQM, bootstrap CI, paired tests, summary tables."""

import math

import numpy as np
import pandas as pd
import pytest

from marl_restore.eval import stats
from marl_restore.eval.report import format_table, render_text


def _frame(values: dict[str, list[float]], metric="ens_mwh", **extra) -> pd.DataFrame:
    rows = []
    for m, vals in values.items():
        for i, v in enumerate(vals):
            rows.append({"method": m, "feeder": "ieee13", "n_crews": 3, "family": "flood", "seed": 100 + i,
                         metric: v, **{k: (f(i) if callable(f) else f) for k, f in extra.items()}})
    return pd.DataFrame(rows)


def test_iqm_hand_computed():
    # 8 values: trim 2 from each end -> mean(3, 4, 5, 6) = 4.5, regardless of order or outliers
    assert stats.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 1000]) == pytest.approx(4.5)
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 8, np.nan]) == pytest.approx(4.5)
    assert math.isnan(stats.iqm([]))


def test_iqm_ci_contains_iqm_and_shrinks_with_n():
    rng = np.random.default_rng(1)
    widths = []
    for n in (20, 200, 2000):
        x = rng.normal(10.0, 2.0, size=n)
        lo, hi = stats.iqm_bootstrap_ci(x, n_boot=1000, seed=0)
        assert lo <= stats.iqm(x) <= hi
        widths.append(hi - lo)
    assert widths[0] > widths[1] > widths[2]
    x = rng.normal(size=50)
    assert stats.iqm_bootstrap_ci(x, seed=3) == stats.iqm_bootstrap_ci(x, seed=3)


def test_paired_median_diff_ci():
    rng = np.random.default_rng(0)
    b = rng.uniform(0, 3000, size=200)
    # a constant shift moves every resample's medians by the same amount: the CI is the shift itself
    d, lo, hi = stats.paired_median_diff_ci(b - 40.0, b, n_boot=500)
    assert d == pytest.approx(-40.0) and lo == pytest.approx(-40.0) and hi == pytest.approx(-40.0)
    # the point estimate is the difference of the medians (hand example: medians 2 and 5), NaN pairs dropped
    d, lo, hi = stats.paired_median_diff_ci([1.0, 2.0, 9.0, np.nan], [5.0, 4.0, 6.0, 0.0], n_boot=500)
    assert d == pytest.approx(2.0 - 5.0) and lo <= hi
    # two policies drawn alike: the interval covers 0, and more storms narrow it
    widths = []
    for n in (50, 800):
        x, y = rng.uniform(0, 3000, size=n), rng.uniform(0, 3000, size=n)
        d, lo, hi = stats.paired_median_diff_ci(x, y, n_boot=1000, seed=1)
        assert lo <= 0.0 <= hi and lo <= d <= hi
        widths.append(hi - lo)
    assert widths[1] < widths[0] / 2
    assert stats.paired_median_diff_ci(x, y, seed=3) == stats.paired_median_diff_ci(x, y, seed=3)
    assert all(np.isnan(stats.paired_median_diff_ci([np.nan], [1.0])))
    with pytest.raises(ValueError, match="a has 2 values and b 3"):
        stats.paired_median_diff_ci([1, 2], [1, 2, 3])


def test_wilcoxon_clear_shift_and_identical():
    rng = np.random.default_rng(0)
    base = rng.uniform(10, 50, size=30)
    df = _frame({"good": list(base), "bad": list(base + 5 + rng.uniform(0, 1, 30)), "same": list(base)})
    pc = stats.paired_comparison(df).set_index(["a", "b"])
    assert list(pc.index) == [("good", "bad"), ("good", "same"), ("bad", "same")]  # each pair once, method order
    assert pc.loc[("good", "bad"), "p_value"] < 1e-4
    assert pc.loc[("good", "bad"), "median_diff"] < -5
    assert pc.loc[("good", "bad"), "a_beats_b"] == 1.0
    assert pc.loc[("good", "bad"), "b_beats_a"] == 0.0
    assert pc.loc[("good", "same"), "p_value"] == 1.0
    assert pc.loc[("good", "same"), "median_diff"] == 0.0
    assert pc.loc[("good", "same"), "ties"] == 1.0
    assert (pc["n"] == 30).all()


def test_share_of_wins_arithmetic():
    # A vs B per scenario: 1<2 win, 5>3 loss, 4=4 tie, 0<9 win, 7<8 win -> A beats B in 3/5
    df = _frame({"A": [1, 5, 4, 0, 7], "B": [2, 3, 4, 9, 8]})
    pc = stats.paired_comparison(df).set_index(["a", "b"])
    ab = pc.loc[("A", "B")]
    assert ab["a_beats_b"] == pytest.approx(3 / 5)
    assert ab["b_beats_a"] == pytest.approx(1 / 5)
    assert ab["ties"] == pytest.approx(1 / 5)
    assert ab["median_diff"] == pytest.approx(-1.0)  # diffs -1, 2, 0, -9, -1
    assert ab["n"] == 5


def test_paired_comparison_pairs_on_scenarios():
    # B's rows shuffled: pairing is by scenario key, not by row order
    df = _frame({"A": [1, 2, 3, 4], "B": [2, 3, 4, 5]})
    df = pd.concat([df[df.method == "A"], df[df.method == "B"].iloc[::-1]])
    pc = stats.paired_comparison(df).set_index(["a", "b"])
    assert pc.loc[("A", "B"), "a_beats_b"] == 1.0
    assert pc.loc[("A", "B"), "median_diff"] == -1.0


def test_summary_table_hand_made():
    df = _frame({"A": [1, 2, 3, 4, 5], "B": [10, 20, 30, 40, 50]},
                travel_km=lambda i: 100.0 * i, crit_t95_min=60.0, runtime_ms_per_replan=2.0,
                replans=lambda i: i, violations=0)
    s = stats.summary_table(df)
    assert list(s.index) == ["A", "B"]  # run order kept
    assert s.loc["A", "ens_mwh_median"] == 3 and s.loc["A", "ens_mwh_q25"] == 2 and s.loc["A", "ens_mwh_q75"] == 4
    assert s.loc["B", "ens_mwh_median"] == 30 and s.loc["B", "ens_mwh_q25"] == 20
    assert s.loc["A", "travel_km_median"] == 200 and s.loc["A", "travel_km_q75"] == 300
    assert s.loc["A", "n"] == 5
    f = stats.formatted_summary(s)
    assert f.loc["A", "ENS (MWh)"] == "3 [2-4]"
    assert f.loc["B", "Travel (km)"] == "200 [100-300]"
    assert list(f.columns[:4]) == ["ENS (MWh)", "Crit. t95 (min)", "Travel (km)", "Runtime/replan (ms)"]
    table, md = format_table(s, title="t")
    assert "3 [2-4]" in md and md.splitlines()[0].startswith("| method |")
    assert "30 [20-40]" in render_text(table)


def test_per_family_and_iqm_table():
    df = pd.concat([_frame({"A": [1, 2, 3, 4]}), _frame({"A": [10, 20, 30, 40]}).assign(family="hurricane")])
    s = stats.per_family_table(df)
    assert s.loc[("flood", "A"), "ens_mwh_median"] == 2.5
    assert s.loc[("hurricane", "A"), "ens_mwh_median"] == 25
    t = stats.iqm_table(_frame({"A": [8, 1, 7, 2, 6, 3, 5, 4]}), n_boot=200)
    assert t.loc["A", "iqm"] == pytest.approx(4.5) and t.loc["A", "ci_lo"] <= 4.5 <= t.loc["A", "ci_hi"]


def test_fmt_num():
    assert stats.fmt_num(30000) == "30k"
    assert stats.fmt_num(28.0) == "28"
    assert stats.fmt_num(0.0123) == "0.0123"
    assert stats.fmt_num(float("nan")) == "-"


def test_summary_table_skips_nan():
    df = _frame({"A": [1.0, np.nan, 3.0], "B": [np.nan, np.nan, np.nan]})
    s = stats.summary_table(df)
    assert s.loc["A", "ens_mwh_median"] == 2.0 and s.loc["A", "n"] == 3
    assert math.isnan(s.loc["B", "ens_mwh_median"])
    assert stats.formatted_summary(s).loc["B", "ENS (MWh)"] == "-"


def test_float_noise_is_a_tie_not_a_win():
    """30 scenarios: 27 differ by < 3e-13 MWh (the same decisions, other float order), 1 win, 2 losses."""
    rng = np.random.default_rng(1)
    base = rng.uniform(50, 300, 30)
    noise = rng.uniform(-2.6e-13, 2.6e-13, 30)
    b = base + noise
    b[0] -= 5.0   # B better
    b[1] += 4.0   # A better... by 4 MWh
    b[2] -= 3.0   # B better
    df = _frame({"A": list(base), "B": list(b)})
    pc = stats.paired_comparison(df).set_index(["a", "b"]).loc[("A", "B")]
    assert pc["a_beats_b"] == pytest.approx(1 / 30) and pc["b_beats_a"] == pytest.approx(2 / 30)
    assert pc["ties"] == pytest.approx(27 / 30)
    # Wilcoxon with the 27 ties as zeros (dropped by zero_method="wilcox"): p 0.59, the figure,
    # where comparing d < 0 exactly had made it "A beats B 30 %, p 0.41"
    assert pc["p_value"] == pytest.approx(0.593, abs=1e-3)
    d = stats.paired_differences(np.array([100.0, 100.0, 1e9]), np.array([100.0 + 5e-7, 100.0 + 2e-6, 1e9 + 0.5]))
    np.testing.assert_allclose(d, [0.0, -2e-6, 0.0], rtol=1e-6)  # 1 Wh absolute; 1e-9 relative (0.5 of 1e9)
