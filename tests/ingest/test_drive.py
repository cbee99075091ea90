"""Drives of several sources (pipeline/ingest/drive.py): grouping files, table sources, clock offsets.

Oracles: the production recording's recording.json (its drive folders and the INS
clock offset it drew), frames read back with python-can + cantools, and the
same table written as CSV and as Parquet.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import can
import cantools
import numpy as np
import pandas as pd
import pytest

from pipeline.artifacts.synth import read_synth
from pipeline.errors import LogFormatError
from pipeline.ingest.drive import align_source, estimate_offset, find_drives, read_table
from pipeline.synth import SynthConfig, run_synth

OFFSET_TOL_S = 0.002  # stated tolerance of the estimated INS clock offset (measured 0.0-1.5 ms on 40-120 s drives)


@dataclass(frozen=True)
class Src:  # what find_drives reads of a profile's SourceSpec
    name: str
    kind: str
    match: str | None = None


SOURCES = [Src("can", "can"), Src("ins", "table", "*_ins.csv")]


@pytest.fixture(scope="module")
def prod(tmp_path_factory) -> tuple[Path, dict]:
    d = tmp_path_factory.mktemp("prod")
    return d, run_synth(SynthConfig(seed=11, episodes=2, duration_s=40.0, format="log", workers=1, recording="production"), d)


def _yaw_rates(root: Path, ep: dict) -> tuple[np.ndarray, np.ndarray]:
    """The ESC's yaw rate [deg/s] on the powertrain bus, received frames with a valid CRC, as a user would decode it."""
    db = cantools.database.load_file(str(root / "suv_production.dbc"))
    assert isinstance(db, cantools.database.can.Database)  # a DBC (load_file's type also allows a CDD)
    esc = db.get_message_by_name("ESC_Dynamics")
    t, v = [], []
    for msg in can.LogReader(str(root / ep["log"])):
        if msg.channel == "can0" and msg.is_rx and not msg.is_extended_id and msg.arbitration_id == esc.frame_id:
            crc = 0xFF
            for byte in bytes(msg.data[:7]):
                crc ^= byte
                for _ in range(8):
                    crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
            if crc ^ 0xFF == msg.data[7]:
                t.append(msg.timestamp)
                v.append(cast("dict[str, float]", esc.decode(bytes(msg.data)))["YawRate"])
    return np.array(t), np.array(v)


def test_a_folder_per_drive(prod, tmp_path: Path) -> None:
    root, m = prod
    logs = tmp_path / "logs"
    shutil.copytree(root / "logs", logs)
    (logs / "suv_001" / "notes.txt").write_text("driver: A\n")
    drives = find_drives(logs, SOURCES)
    assert [d.name for d in drives] == [e["name"] for e in m["episodes"]]
    for d, e in zip(drives, m["episodes"]):
        assert d.folder == logs / e["name"]
        assert d.of("can") == (logs / e["log"].removeprefix("logs/"),) and d.of("ins") == (logs / e["ins"].removeprefix("logs/"),)
    assert drives[1].ignored == (logs / "suv_001" / "notes.txt",) and drives[0].ignored == ()
    one = find_drives(logs / "suv_000", SOURCES)  # a drive folder itself
    assert len(one) == 1 and one[0].name == "suv_000"
    # one source: every log file is a drive, as in v1 (ingest says what is wrong with one of another kind)
    flat = find_drives([logs / "suv_000" / "suv_000.log", logs / "suv_001"], [Src("can", "can")])
    assert [d.name for d in flat] == ["suv_000", "suv_001", "suv_001_ins"] and flat[0].folder is None
    assert flat[0].of("can") == (logs / "suv_000" / "suv_000.log",)


def test_grouping_errors_name_the_folder_and_the_problem(prod, tmp_path: Path) -> None:
    root, _ = prod
    logs = tmp_path / "logs"
    shutil.copytree(root / "logs", logs)
    with pytest.raises(LogFormatError, match="give a drive folder, not one file"):
        find_drives(logs / "suv_000" / "suv_000.log", SOURCES)
    (logs / "suv_000" / "suv_000_ins.csv").unlink()
    with pytest.raises(LogFormatError, match=r"suv_000.*no file of source ins \(match '\*_ins.csv'\)"):
        find_drives(logs, SOURCES)
    shutil.copy(logs / "suv_001" / "suv_001_ins.csv", logs / "suv_001" / "second_ins.csv")
    shutil.copy(logs / "suv_001" / "suv_001_ins.csv", logs / "suv_000" / "suv_000_ins.csv")
    with pytest.raises(LogFormatError, match=r"2 files match sources.ins.match .*second_ins.csv, suv_001_ins.csv"):
        find_drives(logs, SOURCES)
    (logs / "suv_001" / "second_ins.csv").unlink()
    other = tmp_path / "other" / "suv_000"
    shutil.copytree(logs / "suv_000", other)
    with pytest.raises(LogFormatError, match="same drive name as .*suv_000.parquet"):
        find_drives([logs, tmp_path / "other"], SOURCES)
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogFormatError, match="no drive folder found"):
        find_drives(tmp_path / "empty", SOURCES)


def test_csv_and_parquet_tables_give_the_same_samples_and_count_bad_rows(prod, tmp_path: Path) -> None:
    root, m = prod
    csv = root / m["episodes"][0]["ins"]
    df = pd.read_csv(csv)
    cols = ["Latitude (deg)", "Heading (deg)", "AngRateZ (deg/s)"]
    pq_path = tmp_path / "ins.parquet"
    df.to_parquet(pq_path)
    a = read_table(csv, "Time (UTC s)", 1.0, cols)
    b = read_table(pq_path, "Time (UTC s)", 1.0, cols)
    assert a.rows == b.rows == len(df) and len(a.t) == len(df)
    np.testing.assert_array_equal(a.t, b.t)
    for c in cols:
        np.testing.assert_array_equal(a.columns[c], b.columns[c])
    # a millisecond time column, one row with no time and one with an absurd one, one repeated row, one row
    # back in time, one broken line
    ms = df.assign(**{"Time (UTC s)": (df["Time (UTC s)"] * 1000).round()})
    bad = pd.concat([ms.iloc[:10], ms.iloc[[9]], ms.iloc[[5]], ms.iloc[10:20]]).reset_index(drop=True)
    bad.loc[3, "Time (UTC s)"] = np.nan
    bad.loc[4, "Time (UTC s)"] = 1e18
    path = tmp_path / "bad.csv"
    bad.to_csv(path, index=False)
    with open(path, "a") as f:
        f.write("1,2\n")
    r = read_table(path, "Time (UTC s)", 0.001, cols)
    assert r.rejected == {"garbage_line": 2, "bad_timestamp": 1, "out_of_order": 1, "duplicate": 1, "conflicting_duplicate": 0}  # empty time: garbage
    assert r.rows == len(bad) + 1 and len(r.t) == 18 and np.all(np.diff(r.t) > 0)
    np.testing.assert_allclose(r.t, np.delete(df["Time (UTC s)"].to_numpy()[:20], [3, 4]), rtol=0, atol=1e-6)


def test_the_ins_clock_offset_is_estimated_within_tolerance(prod) -> None:
    root, m = prod
    for ep in m["episodes"]:
        t, yaw_rate = _yaw_rates(root, ep)
        ins = pd.read_csv(root / ep["ins"])
        # the INS's yaw rate is clockwise positive; the boot clock and the UTC clock are 1.7e9 s apart
        est = estimate_offset(t, -yaw_rate, ins["Time (UTC s)"].to_numpy(), ins["AngRateZ (deg/s)"].to_numpy())
        assert abs(est.offset_s - ep["ins_clock_offset_s"]) < OFFSET_TOL_S, (ep["name"], est, ep["ins_clock_offset_s"])
        assert est.correlation > 0.99 and est.overlap_s > 0.9 * ep["ins_export"]["rows"] / 50.0


@pytest.mark.parametrize("holes", ["reference", "source", "both"])
def test_the_ins_clock_offset_through_holes_in_either_signal(prod, holes: str) -> None:
    """Holes (gaps above MAX_SAMPLE_GAP_S: the coarse search's sums by FFT of the weights instead of by prefix sums)
    in the yaw rate, the INS's or both: the offset and both halves' still within tolerance of the drawn one."""
    root, m = prod
    ep = m["episodes"][0]
    t, yaw_rate = _yaw_rates(root, ep)
    ins = pd.read_csv(root / ep["ins"])
    ti, vi = ins["Time (UTC s)"].to_numpy(), ins["AngRateZ (deg/s)"].to_numpy()

    def cut(x: np.ndarray) -> np.ndarray:  # keep all but three 1.5 s stretches
        rel = x - x[0]
        return ~(((rel > 5) & (rel < 6.5)) | ((rel > 17) & (rel < 18.5)) | ((rel > 31) & (rel < 32.5)))

    kr = cut(t) if holes in ("reference", "both") else np.ones(len(t), bool)
    ks = cut(ti) if holes in ("source", "both") else np.ones(len(ti), bool)
    est = estimate_offset(t[kr], -yaw_rate[kr], ti[ks], vi[ks])
    truth = ep["ins_clock_offset_s"]
    assert abs(est.offset_s - truth) < OFFSET_TOL_S, (holes, est, truth)
    assert est.halves is not None and all(abs(h - truth) < OFFSET_TOL_S for h in est.halves), (holes, est.halves, truth)


def test_align_source_reports_and_refuses(prod) -> None:
    root, m = prod
    ep = m["episodes"][0]
    t, yaw_rate = _yaw_rates(root, ep)
    ins = pd.read_csv(root / ep["ins"])
    ti = ins["Time (UTC s)"].to_numpy()
    span = (float(t[0]), float(t[-1]))
    clock = align_source(
        "ins",
        [root / ep["ins"]],
        ti,
        None,
        [root / ep["log"]],
        span,
        align=(t, -yaw_rate, ti, ins["AngRateZ (deg/s)"].to_numpy()),
        reference_name="yaw",
    )
    assert clock.method == "estimated" and abs(clock.offset_s - ep["ins_clock_offset_s"]) < OFFSET_TOL_S
    assert span[0] < clock.overlap[0] < clock.overlap[1] < span[1] and clock.to_dict()["reference"] == "yaw"
    given = align_source("ins", [root / ep["ins"]], ti, ep["ins_clock_offset_s"], [root / ep["log"]], span)
    assert given.method == "given" and given.offset_s == ep["ins_clock_offset_s"] and given.correlation is None
    # no offset given: the INS's UTC clock never meets the boot clock
    with pytest.raises(LogFormatError, match=r"sources do not overlap in time: suv_000_ins.csv spans .* suv_000.log spans"):
        align_source("ins", [root / ep["ins"]], ti, 0.0, [root / ep["log"]], span)
    # a signal that is not the reference's: no estimate
    noise = np.random.default_rng(0).normal(size=len(ti))
    with pytest.raises(LogFormatError, match="cannot estimate the clock offset of source ins .*best correlation"):
        align_source("ins", [root / ep["ins"]], ti, None, [root / ep["log"]], span, align=(t, -yaw_rate, ti, noise))
    with pytest.raises(LogFormatError, match="never overlap by 10 s"):
        align_source("ins", [root / ep["ins"]], ti[:200], None, [root / ep["log"]], span, align=(t, -yaw_rate, ti[:200], noise[:200]))


def test_manifest_offset_is_what_the_files_hold(prod) -> None:
    root, m = prod
    synth = read_synth(root)  # the recording as a consumer reads it: sealed, every file checked
    assert len(synth.recording.episodes) == len(m["episodes"])
    for ep in synth.recording.episodes:
        assert ep.ins is not None and ep.ins_clock_offset_s is not None and ep.ins_export is not None
        ins = pd.read_csv(synth.file(ep.ins))
        assert ins["Time (UTC s)"].iloc[0] + ep.ins_clock_offset_s == pytest.approx(ep.ins_export["t_first_can"], abs=1e-6)


@pytest.mark.parametrize("k", [1, 2, 7, 20, 21])
def test_the_smoothing_windows_count_of_points_is_numpys(k: int) -> None:
    """The offset search's box filter counts the window's points of a signal without holes by formula; numpy's
    convolution of ones is the oracle (bit for bit: the estimate's offsets in report.json depend on it)."""
    from pipeline.ingest.drive import _window_counts

    for n in [k, k + 1, 2 * k + 3, 1000, 11995]:
        assert _window_counts(n, k).tobytes() == np.convolve(np.ones(n), np.ones(k), mode="same").tobytes(), n
