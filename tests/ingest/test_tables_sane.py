"""Tables that would be silently wrong, through the real `ddk ingest` (issue 20, cases 4-7 and three clean-but-wrong exits).

Each case states the one outcome its damage calls for. Oracles: the known drive (tests/helpers/drive.py
and its CSV twin), where the test itself knows which rows and cells it broke.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from tests.helpers.cli import clean_error, ddk
from tests.helpers.csv_drive import COLUMNS, write_csv_drive, write_csv_profile
from tests.helpers.drive import DBC, make_drive, write_log
from tests.ingest.test_ingest_drives import DURATION, INS_RATE, OFFSET, _drive, _profile

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _no_params(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no ./params.yaml: the built-in defaults, the paths given here


@pytest.fixture(scope="module")
def frames():
    return make_drive(DURATION, seed=3).messages


def _report(out: Path) -> dict:
    return json.loads((out / "report.json").read_text())


def _csv_case(tmp_path: Path, edit) -> tuple[Path, Path, list[str]]:
    lines = write_csv_drive(tmp_path / "clean.csv").read_text().splitlines()
    bad = edit(list(lines))
    path = tmp_path / "logs" / "a.csv"
    path.parent.mkdir()
    path.write_text("\n".join(bad) + "\n")
    return path, write_csv_profile(tmp_path / "csv.yaml"), lines


def _ingest_csv(path: Path, prof: Path, out: Path):
    return ddk("ingest", "--logs", path, "--profile", prof, "--out", out, "--workers", "1")


# --------------------------------------------------------------------------- case 4: one time, one value


def test_csv_rows_at_one_time_with_different_values_are_both_rejected_identical_ones_are_duplicates(tmp_path) -> None:
    def edit(lines):
        other = lines[100].split(",")
        other[1] = f"{float(other[1]) + 5.0:.9f}"  # pos_e 5 m off at the same time
        lines.insert(101, ",".join(other))
        lines.insert(201, lines[200])  # an exact repeat
        return lines

    path, prof, lines = _csv_case(tmp_path, edit)
    out = _ingest_csv(path, prof, tmp_path / "out")
    assert out.code == 0, out.describe()
    (r,) = _report(tmp_path / "out")["logs"]
    n = len(lines) - 1
    assert r["frames_read"] == n + 2
    assert r["rejected"] == {"garbage_line": 0, "out_of_order": 0, "duplicate": 1, "conflicting_duplicate": 2}
    assert r["frames_decoded"] == n - 1  # the repeat's first copy kept, neither of the clashing rows
    assert r["frames_read"] == r["frames_decoded"] + sum(r["rejected"].values())


# --------------------------------------------------------------------------- case 5: a time column that does not advance


def test_a_csv_whose_time_column_is_constant_is_an_error_naming_the_file(tmp_path) -> None:
    def edit(lines):
        t0 = lines[1].split(",")[0]
        return [lines[0]] + [",".join([t0, *x.split(",")[1:]]) for x in lines[1:]]

    path, prof, lines = _csv_case(tmp_path, edit)
    clean_error(_ingest_csv(path, prof, tmp_path / "out"), path, "time column 'time_ms' does not advance", f"all {len(lines) - 1} rows")


def test_a_table_source_whose_time_column_is_constant_is_an_error_naming_the_file(tmp_path, frames) -> None:
    folder = _drive(tmp_path / "logs", "d0", frames)
    ins = folder / "d0_ins.csv"
    df = pd.read_csv(ins)
    df["Time (s)"] = df["Time (s)"].iloc[0]
    df.to_csv(ins, index=False, float_format="%.12g")
    out = ddk(
        "ingest", "--logs", tmp_path / "logs", "--dbc", DBC, "--profile", _profile(tmp_path, OFFSET), "--out", tmp_path / "out", "--workers", "1"
    )
    clean_error(out, ins, "time column 'Time (s)' does not advance")


# --------------------------------------------------------------------------- case 6: empty cells


def test_empty_cells_are_counted_per_column_apart_from_text_that_is_no_number(tmp_path) -> None:
    col = COLUMNS["vx"]

    def edit(lines):
        j = lines[0].split(",").index(col)
        for i, text in [*((i, "") for i in range(50, 61)), (70, "nan"), (71, "n/a")]:
            f = lines[i].split(",")
            f[j] = text
            lines[i] = ",".join(f)
        return lines

    path, prof, lines = _csv_case(tmp_path, edit)
    out = _ingest_csv(path, prof, tmp_path / "out")
    assert out.code == 0, out.describe()
    rep = _report(tmp_path / "out")
    (r,) = rep["logs"]
    assert r["empty_values"] == {c: (11 if c == col else 0) for c in COLUMNS.values()}
    assert r["bad_values"] == {c: (2 if c == col else 0) for c in COLUMNS.values()}
    assert rep["total"]["empty_values"][col] == 11


def test_empty_cells_of_an_ins_table_are_counted_in_its_source_entry(tmp_path, frames) -> None:
    folder = _drive(tmp_path / "logs", "d0", frames)
    ins = folder / "d0_ins.csv"
    lines = ins.read_text().splitlines()
    j = lines[0].split(",").index("VelForward")
    for i in range(300, 311):
        f = lines[i].split(",")
        f[j] = ""
        lines[i] = ",".join(f)
    ins.write_text("\n".join(lines) + "\n")
    out = ddk(
        "ingest", "--logs", tmp_path / "logs", "--dbc", DBC, "--profile", _profile(tmp_path, OFFSET), "--out", tmp_path / "out", "--workers", "1"
    )
    assert out.code == 0, out.describe()
    rep = _report(tmp_path / "out")
    src = rep["logs"][0]["sources"]["ins"]
    assert src["empty_values"]["VelForward"] == 11 and sum(src["empty_values"].values()) == 11
    assert src["bad_values"]["VelForward"] == 0 and rep["total"]["empty_values"]["ins.VelForward"] == 11


# --------------------------------------------------------------------------- case 7 and the clock's trust checks


def _ingest_drive(tmp_path: Path, prof: Path):
    return ddk("ingest", "--logs", tmp_path / "logs", "--dbc", DBC, "--profile", prof, "--out", tmp_path / "out", "--workers", "1")


def test_an_ins_clock_that_jumps_back_5_s_is_an_error_naming_the_file_and_the_line(tmp_path, frames) -> None:
    folder = _drive(tmp_path / "logs", "d0", frames)
    ins = folder / "d0_ins.csv"
    df = pd.read_csv(ins)
    t = df["Time (s)"].to_numpy().copy()
    after = t > t[0] + 8.0
    df.loc[after, "Time (s)"] = t[after] - 5.0  # the INS clock reset 5 s back, 8 s into the file
    df.to_csv(ins, index=False, float_format="%.12g")
    first = int(np.argmax(after))
    line = first + 2  # 1 = the header
    jump = t[first - 1] - (t[first] - 5.0)
    clean_error(_ingest_drive(tmp_path, _profile(tmp_path)), ins, f"jumps back {jump:.3f} s at line {line}", "clock reset")
    # a given offset cannot be right for both parts either
    clean_error(_ingest_drive(tmp_path, _profile(tmp_path, OFFSET)), ins, f"jumps back {jump:.3f} s at line {line}")


def test_aligned_signals_that_disagree_in_a_stretch_are_refused_with_the_figure(tmp_path, frames) -> None:
    """A monotonic clock, but 1.5 s of the align column from 5 s later (other data there): the whole still
    correlates above 0.9, the 10 s stretch holding them does not."""
    folder = _drive(tmp_path / "logs", "d0", frames)
    ins = folder / "d0_ins.csv"
    df = pd.read_csv(ins)
    col = "AngRateZ (deg/s)"
    k = int(5.0 / INS_RATE)
    lo, hi = int(2.0 / INS_RATE), int(3.5 / INS_RATE)
    df.loc[lo : hi - 1, col] = df[col].to_numpy()[lo + k : hi + k]
    df.to_csv(ins, index=False, float_format="%.12g")
    out = _ingest_drive(tmp_path, _profile(tmp_path))
    clean_error(out, ins, "the signals disagree in", "of the signal's spread, above 0.44")


def test_a_drifting_ins_clock_is_a_warning_in_the_report(tmp_path, frames) -> None:
    """The INS clock runs 4 ms/s fast: the halves' offsets differ by ~46 ms, more than the 20 ms grid step."""
    folder = _drive(tmp_path / "logs", "d0", frames)
    ins = folder / "d0_ins.csv"
    df = pd.read_csv(ins)
    t = df["Time (s)"].to_numpy().copy()
    df["Time (s)"] = t[0] + (t - t[0]) * 1.004
    df.to_csv(ins, index=False, float_format="%.12g")
    out = _ingest_drive(tmp_path, _profile(tmp_path))
    assert out.code == 0, out.describe()
    r = _report(tmp_path / "out")["logs"][0]
    src = r["sources"]["ins"]
    h0, h1 = src["halves"]
    half = 0.5 * (t[-1] - t[0])
    assert abs((h0 - h1) - 0.004 * half) < 0.02, (h0, h1)  # the drift over half the file's span (46 ms), within 20 ms
    assert len(src["warnings"]) == 1 and "clock offset moves by" in src["warnings"][0] and r["warnings"]["clock_drift"] == 1
    assert src["residual"] < 0.1 and src["worst_residual"] <= 0.44


def test_a_clean_drive_reports_its_residual_and_no_warning(tmp_path, frames) -> None:
    _drive(tmp_path / "logs", "d0", frames)
    out = _ingest_drive(tmp_path, _profile(tmp_path))
    assert out.code == 0, out.describe()
    src = _report(tmp_path / "out")["logs"][0]["sources"]["ins"]
    assert abs(src["offset_s"] - OFFSET) < 0.002 and src["correlation"] > 0.99
    assert src["residual"] < 0.05 and src["worst_residual"] < 0.1 and src["warnings"] == []
    assert all(abs(h - OFFSET) < 0.005 for h in src["halves"])


# --------------------------------------------------------------------------- errors that name the culprit


@pytest.fixture()
def blf_logs(tmp_path: Path) -> Path:
    logs = tmp_path / "logs"
    write_log(logs / "a.blf", make_drive(2.0, seed=1).messages)
    return logs


def _can_profile() -> Path:
    return ROOT / "tests" / "fixtures" / "ingest" / "profile.yaml"


def test_a_file_size_limit_names_the_file_being_written(tmp_path, blf_logs) -> None:
    """A write that fails with a real OSError naming no file (RLIMIT_FSIZE: EFBIG, as a full disk gives ENOSPC)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, hard))  # Python ignores SIGXFSZ: the write fails instead
    try:
        out = ddk("ingest", "--logs", blf_logs, "--dbc", DBC, "--profile", _can_profile(), "--out", tmp_path / "out", "--workers", "1")
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert out.code == 2 and "Traceback" not in "\n".join(out.lines), out.describe()
    assert out.last.startswith(f"error: {tmp_path}/.out.tmp-") and out.last.endswith("/a.parquet: cannot write (File too large)"), out.describe()
    assert not (tmp_path / "out").exists()


def _can_mount_tmpfs() -> bool:
    if shutil.which("unshare") is None or sys.platform != "linux":
        return False
    return subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _can_mount_tmpfs(), reason="needs a mount namespace to mount a tiny tmpfs (root, or user namespaces)")
def test_a_full_disk_names_the_file_being_written(tmp_path, blf_logs) -> None:
    full = tmp_path / "full"
    full.mkdir()
    cmd = (
        f"mount -t tmpfs -o size=8k tmpfs {full} && {sys.executable} -m pipeline ingest --logs {blf_logs} --dbc {DBC} "
        f"--profile {_can_profile()} --out {full}/out --workers 1"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True, env=env, cwd=tmp_path)
    last = [x for x in res.stderr.splitlines() if x.strip()][-1]
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert last.startswith(f"error: {full}/.out.tmp-") and last.endswith("/a.parquet: cannot write (No space left on device)"), last


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_a_lock_that_cannot_be_created_is_not_another_run(tmp_path, blf_logs) -> None:
    out = ddk("ingest", "--logs", blf_logs, "--dbc", DBC, "--profile", _can_profile(), "--out", "/proc/x", "--workers", "1")
    clean_error(out, "/proc/.x.lock", "cannot create the output's lock file")
    assert "another" not in out.last


def test_on_bad_log_skip_skips_a_drive_folder_that_lacks_its_table_file(tmp_path, frames) -> None:
    _drive(tmp_path / "logs", "d0", frames)
    bad = _drive(tmp_path / "logs", "d1", frames)
    (bad / "d1_ins.csv").unlink()
    params = tmp_path / "cfg" / "skip.yaml"  # not ./params.yaml: the second run below takes the defaults
    params.parent.mkdir()
    params.write_text(yaml.safe_dump({"ingest": {"on_bad_log": "skip"}}))
    prof = _profile(tmp_path, OFFSET)
    out = ddk("ingest", "--logs", tmp_path / "logs", "--dbc", DBC, "--profile", prof, "--out", tmp_path / "out", "--workers", "1", "--params", params)
    assert out.code == 0, out.describe()
    rep = _report(tmp_path / "out")
    assert rep["total"]["logs"] == 2 and rep["total"]["logs_failed"] == 1
    ok, failed = rep["logs"]
    assert ok["drive"] == "d0" and ok["error"] is None and (tmp_path / "out" / "d0.parquet").is_file()
    assert failed["drive"] == "d1" and failed["log"] == str(bad) and "drive d1: no file of source ins" in failed["error"]
    assert not (tmp_path / "out" / "d1.parquet").exists()
    # the default (fail) still ends the run on it, naming the folder
    out = ddk("ingest", "--logs", tmp_path / "logs", "--dbc", DBC, "--profile", prof, "--out", tmp_path / "o2", "--workers", "1")
    clean_error(out, bad, "no file of source ins")
