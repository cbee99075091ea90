"""`ddk profile check` on everything `ddk ingest` takes: a drive folder of several sources, a folder of drives, a
single log, a folder of logs.

Oracles: the synthetic production recording's own record (recording.json: the INS clock offset it applied, the
frames it wrote that ingest must reject, by reason); for a CSV, the rows the test itself damaged.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

from tests.helpers.cli import ddk
from tests.ingest.test_drive import OFFSET_TOL_S

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def production(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two 40 s drives of the production recording (the offset tolerance of tests/ingest/test_drive.py is for 40 s and longer): per drive folder a BLF (two buses) and the INS CSV."""
    work = tmp_path_factory.mktemp("prod")
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["synth"].update({"recording": "production", "episodes": 2, "duration_s": 40.0, "workers": 1})
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    out = ddk("synth", "--params", work / "params.yaml", "--out", work / "synth")
    assert out.code == 0, out.describe()
    return work / "synth"


def _blocks(lines: list[str]) -> dict[str, list[str]]:
    """Output lines per drive (a drive's block starts with 'NAME (PATH): ...')."""
    out: dict[str, list[str]] = {}
    name = None
    for line in lines:
        m = re.match(r"^(\S+) \(.*\): \d+ rows on the 20 ms grid", line)
        if m:
            name = m.group(1)
            out[name] = []
        elif name is not None and line.startswith("  "):
            out[name].append(line.strip())
    return out


def test_a_folder_of_production_drives(production: Path) -> None:
    rec = json.loads((production / "recording.json").read_text())
    res = ddk("profile", "check", production / "suv_production_profile.yaml", production / "logs", "--dbc", production / "suv_production.dbc")
    assert res.code == 0, res.describe()
    blocks = _blocks(res.lines)
    assert sorted(blocks) == [e["name"] for e in rec["episodes"]]
    for ep in rec["episodes"]:
        lines = blocks[ep["name"]]
        can, ins = lines.index(f"source can (can: {Path(ep['log']).name})"), lines.index(f"source ins (table: {Path(ep['ins']).name})")
        offset = next(x for x in lines if x.startswith("clock offset"))
        m = re.match(r"clock offset ([-+0-9.]+) s \(estimated against ESC_Dynamics\.YawRate, correlation ([0-9.]+)\); covers ([0-9.]+)%", offset)
        assert m, offset
        assert abs(float(m.group(1)) - ep["ins_clock_offset_s"]) < OFFSET_TOL_S  # the offset synth applied to the INS clock
        assert float(m.group(2)) > 0.9 and 50.0 < float(m.group(3)) <= 100.0
        expected: dict[str, int] = {}  # every frame synth wrote for ingest to reject, by reason
        for per in ep["rejects"].values():
            for why, n in per.items():
                expected[why] = expected.get(why, 0) + n
        dropped = next(x for x in lines[can:ins] if x.startswith("frames dropped"))
        assert dict((w, int(n)) for n, w in re.findall(r"(\d+) (\w+)", dropped)) == expected
        channels = {x.split()[0]: x for x in lines if " coverage " in x}
        assert set(channels) == {"x", "y", "yaw", "vx", "vy", "yaw_rate", "steer", "pedal"}
        ins_chans = {x.split()[0] for x in lines[ins:] if " coverage " in x}
        assert ins_chans == {"x", "y", "yaw", "vx", "vy"}  # the INS feeds the pose and velocities, the CAN log the rest
        assert "yaw: no jumps" in lines
    assert res.last.startswith("2 drives; lowest coverage per channel: ")


def test_one_drive_folder_and_its_log_alone(production: Path) -> None:
    profile, dbc = production / "suv_production_profile.yaml", production / "suv_production.dbc"
    drive = production / "logs/suv_000"
    res = ddk("profile", "check", profile, drive, "--dbc", dbc)
    assert res.code == 0, res.describe()
    assert list(_blocks(res.lines)) == ["suv_000"]
    alone = ddk("profile", "check", profile, drive / "suv_000.blf", "--dbc", dbc)  # two sources: a file alone is not a drive
    assert (
        alone.code == 2 and alone.last == f"error: {drive / 'suv_000.blf'}: the profile has 2 sources (can, ins): give a drive folder, not one file"
    )


def test_a_csv_whose_times_are_not_numbers(tmp_path: Path) -> None:
    assert ddk("demo-car", "--out", tmp_path / "car", "--log", "a", "--log", "b", "--duration", "30").code == 0
    assert ddk("profile", "init", "--csv", tmp_path / "car/a.csv", "--out", tmp_path / "p.yaml").code == 0
    lines = (tmp_path / "car/a.csv").read_text().splitlines()
    for i in range(100, 111):  # 11 rows whose time is NaN, as issue 20 found them
        lines[i] = "nan" + lines[i][lines[i].index(",") :]
    (tmp_path / "car/a.csv").write_text("\n".join(lines) + "\n")
    res = ddk("profile", "check", tmp_path / "p.yaml", tmp_path / "car/a.csv")
    assert res.code == 0, res.describe()
    block = _blocks(res.lines)["a"]
    dropped = next(x for x in block if x.startswith("rows dropped"))
    assert sum(int(n) for n in re.findall(r"(\d+) \w+", dropped)) == 11, dropped
    head = res.lines[0]
    covered = float(re.search(r"([0-9.]+)% of its span", head).group(1))  # type: ignore[union-attr]
    assert covered < 100.0  # the rows without a time leave a hole in the span
    both = ddk("profile", "check", tmp_path / "p.yaml", tmp_path / "car")  # a folder of logs: each is a drive
    assert sorted(_blocks(both.lines)) == ["a", "b"] and both.last.startswith("2 drives")
