"""The CSV table reader: the columnar path (pyarrow) and the row path read every cell alike.

Oracle: the cell text itself (Python's float() of it, the counts of what the test broke), not the reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.readers import csv_log, read_csv_log

HEADER = "time_s,a,b,n"
# time, a (decimals), b (decimals), n (whole numbers); what each row holds is said beside it
ROWS = [
    ("0.00", "1.5", "-0.0", "3"),  # -0.0 in a column of decimals stays -0.0
    ("0.01", "nan", "2.25", "4"),  # a literal nan: a bad value of a
    ("0.02", "", "1e3", "5"),  # an empty cell: an empty value of a
    ("0.03", '"0.125"', "inf", "6"),  # quoted number; inf: a bad value of b
    ("", "7", "8", "7"),  # no time: garbage
    ("0.05", ".5", "5.", "8"),
]


def _write(path: Path, rows, blank_after: int | None = None) -> Path:
    lines = [HEADER] + [",".join(r) for r in rows]
    if blank_after is not None:
        lines.insert(blank_after + 1, "")  # a blank line after row `blank_after` (1-based): a row without a time, garbage
    path.write_text("\n".join(lines) + "\n")
    return path


def _no_row_reader(monkeypatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("the row reader was used")

    monkeypatch.setattr(csv_log, "_read_rows", refuse)


def test_numbers_nan_inf_and_empty_cells_take_the_columnar_path_with_the_row_rules(tmp_path, monkeypatch) -> None:
    path = _write(tmp_path / "t.csv", ROWS, blank_after=2)
    _no_row_reader(monkeypatch)
    tab = read_csv_log(path, "time_s", 1.0, ["a", "b", "n"])
    kept = [r for r in ROWS if r[0]]
    assert tab.garbage_lines == 2  # the blank line and the row without a time
    np.testing.assert_array_equal(tab.t, [float(r[0]) for r in kept])
    # line numbers: the header is 1, the blank line after the second row is line 4, the row without a time line 7
    np.testing.assert_array_equal(tab.line, [2, 3, 5, 6, 8])
    for j, c in ((1, "a"), (2, "b"), (3, "n")):
        want = np.array([float(r[j].strip('"')) if r[j] else np.nan for r in kept])
        got = tab.columns[c]
        assert got.tobytes() == want.tobytes() or np.array_equal(got, want, equal_nan=True), c
    assert np.signbit(tab.columns["b"][0])  # "-0.0" of a column of decimals
    assert tab.bad_values == {"a": 1, "b": 1, "n": 0} and tab.empty_values == {"a": 1, "b": 0, "n": 0}


def test_damage_the_columnar_reader_does_not_take_is_read_and_counted_by_the_row_rules(tmp_path) -> None:
    rows = [*ROWS, ("0.06", "abc", "1", "9"), ("0.07", " ", "2", "10")]  # text: a bad value; blanks: empty
    lines = [HEADER] + [",".join(r) for r in rows] + ["0.08,1,2"]  # a row of 3 fields: garbage
    path = tmp_path / "t.csv"
    path.write_text("\n".join(lines) + "\n")
    tab = read_csv_log(path, "time_s", 1.0, ["a", "b", "n"])
    assert tab.garbage_lines == 2 and len(tab.t) == 7
    assert tab.bad_values == {"a": 2, "b": 1, "n": 0} and tab.empty_values == {"a": 2, "b": 0, "n": 0}


@pytest.mark.parametrize("cell, negative", [("-0", False), ("-0.0", True)])
def test_minus_zero_in_a_column_of_whole_numbers_reads_as_pandas_reads_it(tmp_path, cell, negative) -> None:
    """pandas.to_numeric reads a column of integers as integers: "-0" is the integer 0 (+0.0); "-0.0" is a decimal."""
    rows = [("0.00", "1", "1", cell), ("0.01", "1", "1", "2")]
    tab = read_csv_log(_write(tmp_path / "t.csv", rows), "time_s", 1.0, ["n"])
    assert tab.columns["n"][0] == 0.0 and bool(np.signbit(tab.columns["n"][0])) is negative
