"""`ddk profile init` on exports of several real conventions (fixtures built here to look like them).

Oracles: the columns and signals the fixture's author meant for each channel, and, for the race-car CSV, the values
a real ingest with the drafted profile gives against the functions the test wrote.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import can
import numpy as np
import pytest
import yaml

from pipeline.artifacts.ingested import read_log_file
from tests.helpers.cli import ddk

T = 100.0 + 0.01 * np.arange(2001)  # 100 Hz for 20 s
TAU = T - T[0]
TRUE = {  # SI truth of each channel
    "x": 12.0 * TAU,
    "y": 2.0 * np.sin(0.2 * TAU),
    "yaw": 0.4 * np.sin(0.15 * TAU),
    "vx": 12.0 + np.sin(0.3 * TAU),
    "vy": 0.3 * np.cos(0.4 * TAU),
    "yaw_rate": 0.2 * np.sin(0.5 * TAU),
    "steer": 0.05 * np.sin(0.7 * TAU),
}
THROTTLE = 26.8 + 26.8 * np.sin(0.25 * TAU)  # [%] never more than 53.6: the largest seen is no full scale
BRAKE = np.clip(-20.0 * np.sin(0.25 * TAU), 0.0, None)  # [bar]


def _write(path: Path, header: list[str], cols: list[np.ndarray]) -> Path:
    rows = [",".join(header)] + [",".join(f"{c[i]:.6f}" for c in cols) for i in range(len(T))]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def _race_car(path: Path) -> Path:
    """A race car's export: Greek names, units in parentheses, throttle in %."""
    header = ["t (s)", "x (m)", "y (m)", "ψ (rad)", "vx (m/s)", "vy (m/s)", "ψ̇ (rad/s)", "δ (rad)", "throttle (%)", "p_brake (bar)"]
    return _write(path, header, [T, *(TRUE[c] for c in ("x", "y", "yaw", "vx", "vy", "yaw_rate", "steer")), THROTTLE, BRAKE])


def _logger(path: Path) -> Path:
    """A data logger's export: units in brackets, degrees, a compass heading."""
    header = ["Time [s]", "PosX [m]", "PosY [m]", "Heading [deg]", "Velocity X [m/s]", "Velocity Y [m/s]", "Gyro Z [deg/s]"]
    header += ["Steering Wheel Angle [deg]", "Throttle [%]", "Brake Pressure [bar]"]
    heading = (90.0 - np.rad2deg(TRUE["yaw"])) % 360.0
    cols = [T, TRUE["x"], TRUE["y"], heading, TRUE["vx"], TRUE["vy"], np.rad2deg(TRUE["yaw_rate"]), 15.0 * np.rad2deg(TRUE["steer"]), THROTTLE, BRAKE]
    return _write(path, header, cols)


def _vehicle_dynamics(path: Path) -> Path:
    """A simulation tool's names: phi, omega, r-less spellings with suffix units."""
    header = ["time", "X", "Y", "phi", "vx", "vy", "omega", "steer_rad", "throttle_pct", "brake_pct"]
    return _write(path, header, [T, *(TRUE[c] for c in ("x", "y", "yaw", "vx", "vy", "yaw_rate", "steer")), THROTTLE, BRAKE])


CSVS = {
    "race_car": (_race_car, {"yaw": "ψ (rad)", "yaw_rate": "ψ̇ (rad/s)", "vx": "vx (m/s)", "vy": "vy (m/s)"}, (100.0, 20.0)),
    "logger": (_logger, {"yaw": "Heading [deg]", "yaw_rate": "Gyro Z [deg/s]", "vx": "Velocity X [m/s]", "vy": "Velocity Y [m/s]"}, (100.0, 20.0)),
    "vehicle_dynamics": (_vehicle_dynamics, {"yaw": "phi", "yaw_rate": "omega", "vx": "vx", "vy": "vy"}, (100.0, 100.0)),
}


def _channels(text: str) -> dict[str, tuple[dict, str]]:
    """channel -> (its mapping, its line) of a drafted profile."""
    prof = yaml.safe_load(text)
    lines = {ln.split(":", 1)[0].strip(): ln for ln in text.split("channels:", 1)[1].splitlines() if ln.startswith("  ")}
    return {ch: (spec, lines[ch]) for ch, spec in prof["channels"].items()}


@pytest.mark.parametrize("kind", list(CSVS))
def test_csv_exports_are_mapped_without_a_fill_in(kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    make, meant, (throttle_full, brake_full) = CSVS[kind]
    monkeypatch.chdir(tmp_path)
    log = make(tmp_path / f"{kind}.csv")
    res = ddk(
        "profile",
        "init",
        "--csv",
        log,
        "--vehicle",
        "mass=800",
        "--vehicle",
        "lf=1.5",
        "--vehicle",
        "lr=1.6",
        "--vehicle",
        "steering_ratio=15",
        "--out",
        "p.yaml",
    )
    assert res.code == 0, res.describe()
    text = (tmp_path / "p.yaml").read_text(encoding="utf-8")
    chans = _channels(text)
    for ch, col in meant.items():
        spec, line = chans[ch]
        assert spec["columns"] == [col] and "fill in" not in line, line
    pedal, line = chans["pedal"]
    assert pedal["params"]["throttle_full"] == throttle_full and "fill in" not in line, line
    if brake_full == 100.0:
        assert pedal["params"]["brake_full"] == 100.0  # brake in %: full scale 100 too
    assert yaml.safe_load(text)["csv"]["time"]["column"] == {"race_car": "t (s)", "logger": "Time [s]", "vehicle_dynamics": "time"}[kind]
    got = ddk("ingest", "--logs", log, "--profile", "p.yaml", "--out", "out")  # the draft as it is ingests the export
    assert got.code == 0, got.describe()
    df = read_log_file(tmp_path / "out" / f"{kind}.parquet")
    i = np.rint((df["t"].to_numpy() - T[0]) / 0.01).astype(int)
    for ch in ("vx", "vy", "yaw_rate"):  # units read from the name: deg/s scaled to rad/s, m/s left as is
        assert np.abs(df[ch].to_numpy() - TRUE[ch][i]).max() < 1e-4, ch
    yaw = df["yaw"].to_numpy()
    assert np.abs(yaw - yaw[0] - (TRUE["yaw"][i] - TRUE["yaw"][i[0]])).max() < 1e-4  # a compass heading turned into a CCW yaw
    assert df["pedal"].max() < 0.54  # throttle 53.6 % of a full 100, not 100 % of the largest seen


DBC = """VERSION ""
BU_: ECU
BO_ 194 SAS_SteeringAngle: 8 ECU
 SG_ SteeringAngle : 0|16@1- (0.1,0) [-780|780] "deg" ECU
 SG_ SteeringRate : 16|16@1- (1,0) [-2000|2000] "deg/s" ECU
BO_ 195 EPS_Secondary: 8 ECU
 SG_ SteeringAngle2 : 0|16@1- (0.1,0) [-800|800] "deg" ECU
 SG_ MotorTorque : 16|16@1- (0.01,0) [-10|10] "Nm" ECU
BO_ 304 ESP_Dynamics: 8 ECU
 SG_ YawRate : 0|16@1- (0.01,0) [-100|100] "deg/s" ECU
 SG_ VehicleSpeed : 16|16@1+ (0.01,0) [0|300] "km/h" ECU
BO_ 496 Pedals: 8 ECU
 SG_ Throttle : 0|8@1+ (0.5,0) [0|100] "%" ECU
 SG_ BrakePressure : 8|16@1+ (0.1,0) [0|250] "bar" ECU
"""


def test_a_production_dbc_with_a_secondary_steering_sensor_on_a_second_bus(tmp_path: Path) -> None:
    (tmp_path / "car.dbc").write_text(DBC)
    drive = tmp_path / "drive_01"
    drive.mkdir()
    with can.Logger(str(drive / "drive_01.blf")) as w:  # the main sensor and the ESP on channel 0, the secondary on 1
        for k in range(100):
            for fid, ch in ((194, 0), (304, 0), (496, 0), (195, 1)):
                w.on_message_received(can.Message(timestamp=10.0 + 0.01 * k, arbitration_id=fid, is_extended_id=False, channel=ch, data=bytes(8)))
    _write(
        drive / "drive_01_gnss.csv",
        ["time_s", "latitude_deg", "longitude_deg", "heading_deg", "yaw_rate_dps"],
        [T, T * 0 + 48.1, T * 0 + 11.5, T * 0, T * 0],
    )

    alone = ddk("profile", "init", "--dbc", tmp_path / "car.dbc", "--out", tmp_path / "a.yaml")  # no log read
    assert alone.code == 0, alone.describe()
    text = (tmp_path / "a.yaml").read_text()
    chans = _channels(text)
    assert chans["steer"][0]["signals"] == ["SAS_SteeringAngle.SteeringAngle"]  # the main sensor, not EPS_Secondary's nor a rate
    assert chans["steer"][0]["scale"] == pytest.approx(math.pi / 180)
    steer_range = next(ln for ln in text.splitlines() if ln.strip().startswith("steer_range:"))
    assert "the DBC's range of SAS_SteeringAngle.SteeringAngle" in steer_range and "-780 .. 780 deg" in steer_range and "log" not in steer_range
    assert yaml.safe_load(text)["vehicle"]["steer_range"] == pytest.approx([-780 * math.pi / 180, 780 * math.pi / 180], abs=1e-4)
    assert chans["vx"][0]["signals"] == ["ESP_Dynamics.VehicleSpeed"] and chans["vx"][0]["scale"] == pytest.approx(1 / 3.6)
    assert "buses" not in yaml.safe_load(text) and "sources" not in yaml.safe_load(text)

    with_log = ddk("profile", "init", "--dbc", tmp_path / "car.dbc", "--log", drive / "drive_01.blf", "--out", tmp_path / "b.yaml")
    assert with_log.code == 0, with_log.describe()
    prof = yaml.safe_load((tmp_path / "b.yaml").read_text())
    assert prof["buses"] == {"bus0": [0], "bus1": [1]} and prof["default_bus"] == "bus0"
    assert prof["sources"]["table"]["match"] == "*_gnss.csv" and prof["sources"]["table"]["time"]["column"] == "time_s"
    assert prof["sources"]["table"]["align"] == {"column": "yaw_rate_dps", "with": "yaw_rate"}
    assert prof["channels"]["x"] == {"source": "table", "transform": "geodetic_east", "columns": ["latitude_deg", "longitude_deg"]}
    assert prof["channels"]["yaw"]["source"] == "table" and prof["channels"]["yaw"]["transform"] == "compass_heading_deg"
    assert not re.search(r"yaw_rate: .*source: table", (tmp_path / "b.yaml").read_text())  # the CAN's own yaw rate stays
