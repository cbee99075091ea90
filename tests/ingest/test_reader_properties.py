"""Property: `ddk ingest` of a candump log or a CSV export made of random bytes, or random lines mixing good frames
and rows with garbage, never raises a traceback (issue 10, item 8).

Each example ends in one of the corpus's two outcome classes (tests.helpers.cli): a clean error (exit 2, one line
`error: <file>: ...`), or a run that keeps what is good: every frame or row read is decoded or rejected by a
counted reason (report.json: frames_read == frames_decoded + sum(rejected)), and the output rows are finite, on
the 20 ms grid, in time order (nothing made up). Through the real CLI, in-process (typer's runner).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers.cli import Outcome, clean_error, ddk
from tests.helpers.csv_drive import COLUMNS, write_csv_profile
from tests.helpers.drive import DBC, PROFILE, T0

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def params(folder: Path, csv: bool) -> Path:
    p = folder / "params.yaml"
    if not p.exists():
        ingest = (
            {"workers": 1, "dbc": None, "profile": str(write_csv_profile(folder / "csv.yaml"))}
            if csv
            else {"workers": 1, "dbc": str(DBC), "profile": str(PROFILE)}
        )
        p.write_text(yaml.safe_dump({"ingest": ingest}))
    return p


def assert_outcome(res: Outcome, log: Path, out: Path) -> None:
    if res.code != 0:
        clean_error(res, log)
        return
    assert res.exception is None or isinstance(res.exception, SystemExit), res.describe()
    assert not any("Traceback" in x for x in res.lines), res.describe()
    (rep,) = json.loads((out / "report.json").read_text())["logs"]
    assert rep["frames_read"] == rep["frames_decoded"] + sum(rep["rejected"].values()), rep
    df = pd.read_parquet(out / f"{log.stem}.parquet")
    values = df.drop(columns=["t", "segment"]).to_numpy(dtype=float)
    assert np.isfinite(values).all() and np.isfinite(df["t"]).all()
    steps = np.diff(df["t"].to_numpy()) / 0.02
    assert (steps > 0.5).all() and np.allclose(steps, np.round(steps), atol=1e-6)


def ingest(folder: Path, name: str, data: bytes, csv: bool) -> None:
    run = folder / f"run{len(list(folder.glob('run*')))}"
    log = run / "logs" / name
    log.parent.mkdir(parents=True)
    log.write_bytes(data)
    res = ddk("ingest", "--logs", log.parent, "--out", run / "out", "--params", params(folder, csv))
    assert_outcome(res, log, run / "out")


# ---------------------------------------------------------------- candump

# Frames of the test DBC (0x100-0x103: INS, 0x200 ESC, 0x201 SAS, 0x202 PCM) with random payloads, and garbage.
_IDS = ("100", "101", "102", "103", "200", "201", "202", "7FF", "12345678")


@st.composite
def candump_line(draw: st.DrawFn) -> str:
    t = T0 + draw(st.floats(0.0, 5.0, allow_nan=False))
    kind = draw(st.sampled_from(("frame", "frame", "frame", "garbage", "odd")))
    if kind == "frame":
        payload = draw(st.binary(min_size=0, max_size=8)).hex().upper()
        return f"({t:.6f}) can0 {draw(st.sampled_from(_IDS))}#{payload}\n"
    if kind == "odd":  # near misses: remote, FD, error frames, odd hex, missing parts
        return draw(
            st.sampled_from(
                (
                    f"({t:.6f}) can0 100#R\n",
                    f"({t:.6f}) can0 100##1DEAD\n",
                    f"({t:.6f}) can0 20000080#0000000000000000\n",
                    f"({t:.6f}) can0 100#ABC\n",
                    f"({t:.6f}) can0\n",
                    f"({t}) vcan1 201#01020304\n",
                    "() can0 100#00\n",
                )
            )
        )
    return draw(st.text(max_size=40)) + "\n"


@SETTINGS
@given(data=st.binary(max_size=400))
def test_ingest_of_a_candump_log_of_random_bytes_is_a_clean_error_or_counted(tmp_path: Path, data: bytes) -> None:
    ingest(tmp_path, "r.log", data, csv=False)


@SETTINGS
@given(lines=st.lists(candump_line(), max_size=80))
def test_ingest_of_random_candump_lines_is_a_clean_error_or_counted(tmp_path: Path, lines: list[str]) -> None:
    ingest(tmp_path, "r.log", "".join(lines).encode(), csv=False)


# ---------------------------------------------------------------- CSV

_HEADER = ",".join(["time_ms", *COLUMNS.values()])
_CELL = st.one_of(
    st.floats(-1e3, 1e3, allow_nan=False).map(lambda v: f"{v:.6f}"),
    st.sampled_from(("", "nan", "NaN", "inf", "-inf", "abc", '"1,5"', "1e400", "0x10", " ", "1.2.3", "\x00", "é")),
)


@st.composite
def csv_row(draw: st.DrawFn) -> str:
    t = (T0 + draw(st.floats(0.0, 3.0, allow_nan=False))) * 1000.0
    cells = draw(st.lists(_CELL, min_size=len(COLUMNS) - 2, max_size=len(COLUMNS) + 1))
    return ",".join([draw(st.sampled_from((f"{t:.3f}", f"{t:.3f}", "", "x"))), *cells]) + "\n"


@SETTINGS
@given(data=st.binary(max_size=400))
def test_ingest_of_a_csv_of_random_bytes_is_a_clean_error_or_counted(tmp_path: Path, data: bytes) -> None:
    ingest(tmp_path, "r.csv", data, csv=True)


@SETTINGS
@given(rows=st.lists(csv_row(), max_size=60), header=st.sampled_from((_HEADER, _HEADER, "\ufeff" + _HEADER, _HEADER.replace("time_ms", "t"))))
def test_ingest_of_a_csv_with_random_rows_is_a_clean_error_or_counted(tmp_path: Path, rows: list[str], header: str) -> None:
    ingest(tmp_path, "r.csv", (header + "\n" + "".join(rows)).encode(), csv=True)
