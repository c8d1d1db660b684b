"""eval.report: markdown escaping, table shapes (rich and markdown), plain text, and the box-plot file."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from marl_restore.eval import report
from marl_restore.eval.report import BOX_METRICS, box_plots, format_frame, format_table, render_text, to_markdown
from marl_restore.eval.stats import summary_table


def _rows(md: str) -> list[list[str]]:
    """Cells of a markdown table, splitting on unescaped pipes."""
    out = []
    for line in md.splitlines():
        assert line.startswith("|") and line.endswith("|"), line
        cells, cur, i = [], "", 1
        while i < len(line) - 1:
            if line[i] == "\\" and line[i + 1] == "|":
                cur += "|"
                i += 2
                continue
            if line[i] == "|":
                cells.append(cur.strip())
                cur = ""
            else:
                cur += line[i]
            i += 1
        cells.append(cur.strip())
        out.append(cells)
    return out


def test_markdown_table_by_hand():
    f = pd.DataFrame({"method": ["greedy", "random"], "ENS (MWh)": ["1.5 [1-2]", "3 [2-4]"]})
    assert to_markdown(f) == ("| method | ENS (MWh) |\n"
                              "| --- | --- |\n"
                              "| greedy | 1.5 [1-2] |\n"
                              "| random | 3 [2-4] |")


def test_markdown_escapes_pipes_in_cells():
    f = pd.DataFrame({"a": ["x|y", "plain"], "b": ["|", "z"]})
    md = to_markdown(f)
    assert md.splitlines()[2] == "| x\\|y | \\| |"
    rows = _rows(md)
    assert all(len(r) == 2 for r in rows)
    assert rows[2:] == [["x|y", "|"], ["plain", "z"]]


def test_markdown_escapes_pipes_in_headers():
    f = pd.DataFrame({"a|b": ["1"], "c": ["2"]})
    rows = _rows(to_markdown(f))
    assert [len(r) for r in rows] == [2, 2, 2]


def test_markdown_keeps_a_multi_line_cell_in_its_row():
    f = pd.DataFrame({"a": ["line 1\nline 2"], "b": ["x"]})
    assert len(to_markdown(f).splitlines()) == 3


def test_index_levels_become_leading_columns():
    f = pd.DataFrame({"family": ["flood", "flood", "wind"], "method": ["a", "b", "a"], "v": ["1", "2", "3"]})
    md = to_markdown(f.set_index(["family", "method"]))
    rows = _rows(md)
    assert rows[0] == ["family", "method", "v"] and rows[4] == ["wind", "a", "3"]
    assert _rows(to_markdown(f))[0] == ["family", "method", "v"]  # a RangeIndex is dropped
    named = f.set_index("method")
    assert _rows(to_markdown(named))[0] == ["method", "family", "v"]


def test_format_frame_shapes_and_alignment():
    f = pd.DataFrame({"method": ["a", "b", "c"], "n": [1, 2, 3], "x": [0.5, 1.5, 2.5]}).set_index("method")
    table, md = format_frame(f, title="Results by method")
    assert table.title == "Results by method" and len(table.columns) == 3 and table.row_count == 3
    assert [c.header for c in table.columns] == ["method", "n", "x"]
    assert [c.justify for c in table.columns] == ["left", "right", "right"]
    rows = _rows(md)
    assert len(rows) == 2 + 3 and all(len(r) == 3 for r in rows)
    assert rows[2] == ["a", "1", "0.5"]
    text = render_text(table)
    assert "Results by method" in text and "0.5" in text and "\x1b[" not in text
    for m in ("a", "b", "c"):
        assert m in text


def test_format_table_formats_a_numeric_summary():
    df = pd.DataFrame({"method": ["a"] * 4 + ["b"] * 4, "ens_mwh": [1.0, 2.0, 3.0, 4.0, 10.0, 20.0, 30.0, 40.0],
                       "travel_km": [5.0] * 8})
    s = summary_table(df)
    table, md = format_table(s, title="Summary")
    rows = _rows(md)
    assert rows[0] == ["method", "ENS (MWh)", "Travel (km)", "n"]
    # medians and quartiles by hand (linear interpolation): a: 2.5 [1.75-3.25]; b: 25 [17.5-32.5]
    assert rows[2] == ["a", "2.5 [1.75-3.25]", "5 [5-5]", "4"]
    assert rows[3] == ["b", "25 [17.5-32.5]", "5 [5-5]", "4"]
    assert table.row_count == 2 and len(table.columns) == 4
    # an already formatted frame passes through
    pre = pd.DataFrame({"method": ["a"], "ENS": ["x"]}).set_index("method")
    assert _rows(format_table(pre)[1]) == [["method", "ENS"], ["---"] * 2, ["a", "x"]]


def _results(methods=("a", "b"), n=6, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for m in methods:
        for i in range(n):
            rows.append({"method": m, "ens_mwh": rng.uniform(1, 10), "crit_t95_min": rng.uniform(10, 500),
                         "travel_km": rng.uniform(5, 50), "runtime_ms_per_replan": rng.uniform(0.1, 2.0)})
    return pd.DataFrame(rows)


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_box_plot_file_written(tmp_path):
    out = box_plots(_results(), tmp_path / "plots" / "box.png", title="t")
    assert out == tmp_path / "plots" / "box.png"
    # 4 metrics in a 2 x 2 grid, 2 methods: max(6, 1.3 * 2 * 2 + 2) = 7.2 in wide, 2 * 3.6 in high, at 120 dpi
    assert _png_size(out) == (864, 864)
    assert [p.name for p in (tmp_path / "plots").iterdir()] == ["box.png"]  # no temporary file left
    assert [m for m, _, _ in BOX_METRICS] == ["ens_mwh", "crit_t95_min", "travel_km", "runtime_ms_per_replan"]
    assert [log for _, _, log in BOX_METRICS] == [False, False, False, True]


def test_box_plot_skips_absent_metrics_and_bad_values(tmp_path):
    df = _results(methods=("a", "b", "c", "d", "e"))[["method", "ens_mwh"]].copy()
    df.loc[0, "ens_mwh"] = np.nan
    df.loc[1, "ens_mwh"] = np.inf
    out = box_plots(df, tmp_path / "one.png")
    # one metric: 1 x 1 grid, 5 methods: max(6, 1.3 * 5 + 2) = 8.5 in by 3.6 in at 120 dpi
    assert _png_size(out) == (1020, 432)
    # a timing metric with only non-positive values (log axis) still gives a plot
    t = pd.DataFrame({"method": ["a", "a"], "runtime_ms_per_replan": [0.0, -1.0]})
    assert _png_size(box_plots(t, tmp_path / "t.png")) == (720, 432)


def test_box_plot_replaces_an_existing_file_atomically(tmp_path, monkeypatch):
    target = tmp_path / "box.png"
    target.write_bytes(b"old")
    box_plots(_results(), target)
    assert _png_size(target)[0] > 0
    # a failing save leaves the previous file and no temporary file behind

    def boom(self, fh, **kw):
        fh.write(b"partial")
        raise OSError("disk full")

    from matplotlib.figure import Figure

    monkeypatch.setattr(Figure, "savefig", boom)
    before = target.read_bytes()
    with pytest.raises(OSError, match="disk full"):
        report.box_plots(_results(), target)
    assert target.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["box.png"]
