"""The paper's study: its cells and configs, Tables II-IV from rows with a known answer, the files,
and the command line's one-line errors."""

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from marl_restore.cli import app
from marl_restore.eval.runner import add_bound_rows
from marl_restore.eval.study import STUDIES, gap_table, paper_tables, parse_cells, save_study, study_configs

runner = CliRunner()


def test_the_paper_study_is_the_papers_sweep():
    s = STUDIES["paper"]
    assert s.cells == (("ieee13", (3, 6, 9)), ("ieee123", (6, 12, 18))) and s.n_scenarios == 300
    assert set(s.methods) == {"mappo", "milp", "greedy-value", "travel-aware", "imitation", "random", "hindsight"}
    assert STUDIES["paper-rules"].rules == "paper" and s.rules == "v2"
    cfgs = study_configs(s, n_scenarios=5)
    assert [(c.feeder, c.n_crews) for c in cfgs] == [("ieee13", 3), ("ieee13", 6), ("ieee13", 9),
                                                      ("ieee123", 6), ("ieee123", 12), ("ieee123", 18)]
    assert all(c.family == "mixed" and c.split == "test" and c.n_scenarios == 5 for c in cfgs)
    assert cfgs[0].policy_options["milp"] == {"preset": "paper"}
    assert study_configs(s, 5, milp_cap_s=2.0)[0].policy_options["milp"] == {"time_limit_s": 2.0}
    from marl_restore.policies import make_policy

    assert make_policy("milp", preset="paper").time_limit_s == 30.0 and make_policy("milp").time_limit_s == 1.0
    assert study_configs(STUDIES["paper-rules"], 5)[0].preset == "paper"


def test_cells_parse_and_bad_cells_fail_with_one_line():
    s = parse_cells("ieee13:3,6; ieee123:12", STUDIES["paper"])
    assert s.cells == (("ieee13", (3, 6)), ("ieee123", (12,)))
    for bad in ("", "ieee13", "ieee13:x", ":3", "ieee13:0"):
        with pytest.raises(ValueError, match="--cells") as ei:
            parse_cells(bad, STUDIES["paper"])
        assert "\n" not in str(ei.value)


def _rows():
    """Two methods and the hindsight incumbent on two cells, two scenarios each, known values."""
    rows = []
    for feeder, k in (("ieee13", 3), ("ieee123", 6)):
        for i, seed in enumerate((10, 11)):
            for m, ens in (("milp", 10.0 + i), ("greedy-value", 20.0 + 2 * i), ("hindsight", 9.0 + i)):
                rows.append({"method": m, "feeder": feeder, "n_crews": k, "family": "hurricane", "seed": seed,
                             "scenario": i, "fingerprint": f"{feeder}{seed}", "ens_mwh": ens,
                             "crit_t95_min": 100.0 * (i + 1), "travel_km": 5.0, "runtime_ms_per_replan": 2.0,
                             "bound_mwh": 8.0 if m == "hindsight" else np.nan})
    frames = [add_bound_rows(pd.DataFrame([r for r in rows if r["feeder"] == f])) for f in ("ieee13", "ieee123")]
    return pd.concat(frames, ignore_index=True)


def test_tables_in_the_papers_layout_by_hand():
    df = _rows()
    t = paper_tables(df)
    t2 = t["table2_ens"]
    assert list(t2.columns) == ["ieee13 K=3", "ieee123 K=6"]
    assert list(t2.index) == ["milp", "greedy-value", "hindsight", "hindsight-bound"]
    # median of (10, 11) = 10.5, quartiles 10.25 and 10.75; greedy (20, 22): 21 [20.5-21.5]
    assert t2.loc["milp", "ieee13 K=3"] == "10.5 [10.2-10.8]"
    assert t2.loc["greedy-value", "ieee123 K=6"] == "21.0 [20.5-21.5]"
    assert t2.loc["hindsight-bound", "ieee13 K=3"] == "8.00 [8.00-8.00]"
    assert t["table3_crit_t95"].loc["milp", "ieee13 K=3"] == "150.0 [125.0-175.0]"
    assert t["table4_runtime"].loc["greedy-value", "ieee123 K=6"] == "2.00 [2.00-2.00]"
    # gap of total ENS to the total bound: milp (21 - 16) / 16 = +31.25 %, greedy (42 - 16) / 16 = +162.5 %
    g = gap_table(df)
    assert g.loc["milp", "ieee13 K=3"] == "+31.2 %" and g.loc["greedy-value", "ieee123 K=6"] == "+162.5 %"
    assert g.loc["hindsight-bound", "ieee13 K=3"] == "+0.0 %"


def test_save_study_writes_every_table_and_the_plot(tmp_path):
    paths = save_study(_rows(), tmp_path, STUDIES["paper"], wall_s=12.0)
    for name in ("results", "table2_ens", "table2_gap_to_bound", "table3_crit_t95", "table4_travel", "table4_runtime",
                 "tables", "box_plots"):
        assert paths[name].is_file(), name
    md = (tmp_path / "tables.md").read_text()
    assert "Table II" in md and "wall time 12 s" in md and "10.5 [10.2-10.8]" in md
    assert (tmp_path / "box_plots.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args, msg", [
    (["--preset", "tables"], "--preset 'tables': choose none or one of paper, paper-rules"),
    (["--preset", "paper", "--cells", "ieee13:x"], "--cells 'ieee13:x'"),
    (["--cells", "ieee13:3"], "--cells selects cells of a --preset study"),
    (["--preset", "paper", "--cells", "ieee13:3", "--milp-cap", "-1"], "--milp-cap -1.0: must be > 0"),
    (["--methods", "greedy-value", "--milp-cap", "1"], "--milp-cap is for the milp method"),
    (["--rules", "v3"], "--rules 'v3': choose one of"),
])
def test_study_options_fail_with_one_line(tmp_path, args, msg):
    res = runner.invoke(app, ["eval", "--out", str(tmp_path / "o"), *args])
    assert res.exit_code != 0
    assert msg in res.output and "Traceback" not in res.output


def test_one_set_of_bound_rows_with_both_hindsight_incumbents():
    """``hindsight`` and ``hindsight-milp`` both carry the scenario's bound: it is written once, after the
    first of them, and every row's gap is to it."""
    rows = [{"method": m, "feeder": "ieee13", "n_crews": 3, "family": "hurricane", "seed": 10 + i, "scenario": i,
             "fingerprint": f"f{i}", "ens_mwh": ens + i, "bound_mwh": 8.0 + i if m.startswith("hindsight") else np.nan}
            for m, ens in (("milp", 12.0), ("hindsight", 10.0), ("hindsight-milp", 9.0)) for i in range(2)]
    out = add_bound_rows(pd.DataFrame(rows))
    assert list(dict.fromkeys(out["method"])) == ["milp", "hindsight", "hindsight-bound", "hindsight-milp"]
    b = out[out["method"] == "hindsight-bound"]
    assert list(b["ens_mwh"]) == [8.0, 9.0]
    assert list(out.loc[out["method"] == "hindsight-milp", "gap_to_bound_mwh"]) == [1.0, 1.0]
