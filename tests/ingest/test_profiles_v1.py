"""Every v1 profile is valid (docs/contracts.md): each older spelling in tests/fixtures/profiles_v1/ ingests a log.

Oracle: the functions of time the test writes into the log (CSV) or the drive helper encodes (CAN), at the grid times.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.artifacts.ingested import read_log_file
from pipeline.ingest.stage import ingest_log
from tests.helpers.cli import ddk
from tests.helpers.drive import DBC, QUANT, make_drive, truth, write_log

V1 = Path(__file__).resolve().parents[1] / "fixtures" / "profiles_v1"
T0 = 100.0


def _signals(t: np.ndarray) -> dict[str, np.ndarray]:
    tau = t - T0
    return {
        "x(m)": 10.0 * tau,
        "y(m)": np.sin(0.2 * tau),
        "heading(rad)": 0.1 * np.sin(0.3 * tau),
        "vx(m/s)": 10.0 + np.sin(0.5 * tau),
        "vy(m/s)": 0.2 * np.cos(0.4 * tau),
        "yaw_rate(rad/s)": 0.03 * np.cos(0.3 * tau),
        "steer(rad)": 0.05 * np.sin(0.7 * tau),
        "pedal(-)": 0.3 * np.sin(0.2 * tau),
    }


def _csv(path: Path) -> Path:
    """A logger export whose header's first name carries the comment mark: `# time(s),x(m),...`, 50 Hz for 10 s."""
    t = T0 + 0.02 * np.arange(501)
    cols = _signals(t)
    lines = ["# time(s)," + ",".join(cols)]
    lines += [f"{ti:.3f}," + ",".join(f"{cols[c][i]:.6f}" for c in cols) for i, ti in enumerate(t)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("profile", ["csv_hash_time.yaml", "csv_plain_time.yaml"])
def test_a_v1_csv_profile_names_the_time_column_with_or_without_the_headers_mark(
    profile: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    _csv(tmp_path / "lap.csv")
    out = ddk("ingest", "--logs", tmp_path / "lap.csv", "--profile", V1 / profile, "--out", tmp_path / "out")
    assert out.code == 0, out.describe()
    df = read_log_file(tmp_path / "out/lap.parquet")
    assert len(df) == 501 and df["segment"].nunique() == 1
    want = _signals(df["t"].to_numpy())
    assert np.allclose(df["vx"], want["vx(m/s)"], atol=1e-5) and np.allclose(df["pedal"], want["pedal(-)"], atol=1e-5)


def test_a_v1_can_profile_of_signals(tmp_path: Path) -> None:
    log = write_log(tmp_path / "drive.blf", make_drive(duration=3.0).messages)
    rep = ingest_log(log, DBC, V1 / "can_signals.yaml", tmp_path / "out")
    assert rep.output is not None
    df = read_log_file(rep.output)
    assert len(df) > 100
    want = truth(df["t"].to_numpy())
    for ch in ("vx", "yaw_rate", "steer"):
        assert np.abs(df[ch].to_numpy() - want[ch]).max() < QUANT[ch] + 1e-3, ch
