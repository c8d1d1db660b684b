"""grid.io: one CSV file parsed into a Table; every error names the file, the data row and the problem."""

from __future__ import annotations

from pathlib import Path

import pytest

from marl_restore.grid.io import FeederFormatError, Table, read_table


def _table(tmp_path: Path, text: str, required=("a",), name: str = "t.csv") -> Table:
    (tmp_path / name).write_text(text, encoding="utf-8")
    return read_table(tmp_path, name, required)


def _refused(call, row, word):
    with pytest.raises(FeederFormatError) as ei:
        call()
    err = ei.value
    assert err.row == row, str(err)
    assert word in err.problem, str(err)
    return err


# ------------------------------------------------------------------------------------ read_table
def test_rows_are_dicts_numbered_from_one(tmp_path):
    tab = _table(tmp_path, "a,b\n1,x\n2,y\n", required=("a", "b"))
    assert len(tab) == 2
    assert list(tab) == [(1, {"a": "1", "b": "x"}), (2, {"a": "2", "b": "y"})]
    assert tab.path == tmp_path / "t.csv"


def test_header_names_are_stripped_and_a_bom_is_ignored(tmp_path):
    (tmp_path / "t.csv").write_bytes("\ufeff a , b\n1,2\n".encode("utf-8"))
    tab = read_table(tmp_path, "t.csv", ["a", "b"])
    assert tab.rows == [{"a": "1", "b": "2"}]


def test_short_row_gives_empty_cells(tmp_path):
    tab = _table(tmp_path, "a,b,c\n1\n", required=("a",))
    assert tab.rows == [{"a": "1", "b": "", "c": ""}]


def test_missing_required_file_and_optional_file(tmp_path):
    err = _refused(lambda: read_table(tmp_path, "nope.csv", ["a"]), None, "missing")
    assert Path(err.file).name == "nope.csv" and "nope.csv" in str(err)
    assert read_table(tmp_path, "nope.csv", ["a"], optional=True) is None


def test_missing_columns_are_named_on_row_zero(tmp_path):
    err = _refused(lambda: _table(tmp_path, "a,c\n1,2\n", required=("a", "base_kv", "phase_count")), 0, "base_kv")
    assert "phase_count" in err.problem and str(err).startswith(str(tmp_path / "t.csv") + ", row 0:")


def test_extra_cells_name_their_row(tmp_path):
    _refused(lambda: _table(tmp_path, "a,b\n1,2\n3,4\n5,6,7\n", required=("a",)), 3, "cells")


def test_extra_cells_row_matches_the_data_row_after_a_blank_line(tmp_path):
    text = "a,b\n1,2\n\n5,6,7\n"
    _refused(lambda: _table(tmp_path, text, required=("a",)), 2, "cells")


def test_blank_lines_are_skipped_in_the_data_rows(tmp_path):
    tab = _table(tmp_path, "a\n1\n\n2\n", required=("a",))
    assert [(r, rec["a"]) for r, rec in tab] == [(1, "1"), (2, "2")]
    row, rec = list(tab)[1]
    _refused(lambda: tab.bool(row, rec, "a"), 2, "true")  # a cell error below the blank line: row 2


def test_not_utf8_is_a_file_level_error(tmp_path):
    (tmp_path / "t.csv").write_bytes("a\ncaf\xe9\n".encode("latin-1"))
    err = _refused(lambda: read_table(tmp_path, "t.csv", ["a"]), None, "UTF-8")
    assert Path(err.file).name == "t.csv"


def test_error_message_format():
    err = FeederFormatError("x/y.csv", 4, "bad")
    assert (err.file, err.row, err.problem) == ("x/y.csv", 4, "bad")
    assert str(err) == "x/y.csv, row 4: bad"
    assert str(FeederFormatError("y.csv", None, "bad")) == "y.csv: bad"
    assert isinstance(err, ValueError)


# ------------------------------------------------------------------------------------ cell parsers
@pytest.fixture()
def tab(tmp_path):
    return Table(tmp_path / "t.csv", [])


@pytest.mark.parametrize("raw,value", [("1", 1.0), (" 2.5 ", 2.5), ("-3e2", -300.0), ("0", 0.0), (".5", 0.5)])
def test_float_parses_numbers(tab, raw, value):
    assert tab.float(7, {"x": raw}, "x") == value


@pytest.mark.parametrize("raw,word", [("lots", "number"), ("1,5", "number"), ("nan", "finite"),
                                      ("inf", "finite"), ("-Infinity", "finite"), ("", "empty"), ("  ", "empty")])
def test_float_refuses(tab, raw, word):
    _refused(lambda: tab.float(7, {"x": raw}, "x"), 7, word)


def test_float_default_only_for_an_empty_cell(tab):
    assert tab.float(1, {"x": ""}, "x", 4.5) == 4.5
    assert tab.float(1, {}, "x", 4.5) == 4.5  # column absent
    assert tab.float(1, {"x": "2"}, "x", 4.5) == 2.0
    assert tab.float(1, {"x": ""}, "x", 0.0) == 0.0  # a zero default is a default
    _refused(lambda: tab.float(1, {"x": "abc"}, "x", 4.5), 1, "number")


@pytest.mark.parametrize("raw,value", [("3", 3), ("3.0", 3), ("-2", -2), (" 10 ", 10)])
def test_int_parses_integers(tab, raw, value):
    v = tab.int(2, {"n": raw}, "n")
    assert v == value and isinstance(v, int)


def test_int_refuses_fractions_and_uses_defaults(tab):
    _refused(lambda: tab.int(5, {"n": "2.5"}, "n"), 5, "integer")
    _refused(lambda: tab.int(5, {"n": "x"}, "n"), 5, "number")
    _refused(lambda: tab.int(5, {"n": ""}, "n"), 5, "empty")
    assert tab.int(5, {"n": ""}, "n", 0) == 0
    assert tab.int(5, {"n": ""}, "n", 7) == 7


@pytest.mark.parametrize("raw,value", [("true", True), ("TRUE", True), (" Yes ", True), ("1", True), ("y", True),
                                       ("false", False), ("No", False), ("0", False), ("n", False)])
def test_bool_spellings(tab, raw, value):
    assert tab.bool(3, {"b": raw}, "b") is value


def test_bool_refuses_and_defaults(tab):
    _refused(lambda: tab.bool(3, {"b": "maybe"}, "b"), 3, "true")
    _refused(lambda: tab.bool(3, {"b": ""}, "b"), 3, "true")
    _refused(lambda: tab.bool(3, {"b": "2"}, "b"), 3, "true")
    assert tab.bool(3, {"b": ""}, "b", True) is True
    assert tab.bool(3, {"b": ""}, "b", False) is False
    assert tab.bool(3, {"b": "no"}, "b", True) is False


def test_text_required_and_allowed(tab):
    assert tab.text(1, {"k": " line "}, "k") == "line"
    assert tab.text(1, {"k": "fuse"}, "k", ("breaker", "fuse")) == "fuse"
    err = _refused(lambda: tab.text(1, {"k": "relay"}, "k", ("breaker", "fuse")), 1, "relay")
    assert "breaker" in err.problem and "fuse" in err.problem
    _refused(lambda: tab.text(9, {"k": ""}, "k"), 9, "empty")


def test_unique_is_case_insensitive_and_names_both_rows(tmp_path):
    tab = _table(tmp_path, "name\nL1\nL2\nl1\n", required=("name",))
    err = _refused(lambda: tab.unique("name"), 3, "duplicate")
    assert "'l1'" in err.problem and "row 1" in err.problem
    ok = _table(tmp_path, "name\nL1\nL2\n", required=("name",))
    ok.unique("name")  # no error
    exact = _table(tmp_path, "name\nL1\nl1\n", required=("name",))
    exact.unique("name", key=str)  # a case-sensitive key accepts them


def test_error_names_the_table_file(tmp_path):
    tab = _table(tmp_path, "a\nx\n", name="loads.csv")
    with pytest.raises(FeederFormatError) as ei:
        for r, rec in tab:
            tab.float(r, rec, "a")
    assert Path(ei.value.file).name == "loads.csv" and ei.value.row == 1
