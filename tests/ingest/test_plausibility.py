"""Nothing silently wrong at decode (issue 20): values outside the DBC, one time with two values, a clock that
does not advance -- through the real `ddk ingest` on BLF logs written with python-can.

Oracles: the DBC's ranges read with cantools (not the plan), the frames the test itself damaged (it knows how
many and which), the clean log's ingest for the rows the damage cannot reach.
"""

from __future__ import annotations

import json
from pathlib import Path

import can
import cantools
import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.decode.messages import decode_frames
from pipeline.decode.plan import compile_plan, load_dbc
from pipeline.decode.screening import FrameScreen, screen_frames
from pipeline.profile.load import profile_from_dict
from pipeline.readers.frames import from_messages
from tests.helpers.cli import Outcome, clean_error, ddk
from tests.helpers.drive import DBC, PROFILE, make_drive, write_log

ONES = {"INS_Heading", "Pedal_Status", "Brake_Status"}  # messages whose all-ones payload lies outside the DBC range
STRETCH = (1.0, 1.5)  # [s] relative: the damaged stretch


@pytest.fixture(scope="module")
def messages() -> list[can.Message]:
    return make_drive(3.0, seed=11).messages


def _params(tmp_path: Path, profile: Path = PROFILE) -> Path:
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump({"ingest": {"workers": 1, "dbc": str(DBC), "profile": str(profile)}}))
    return p


def _ingest(tmp_path: Path, msgs: list[can.Message], profile: Path = PROFILE, name: str = "drive") -> tuple[Outcome, dict | None, Path]:
    log = write_log(tmp_path / "logs" / f"{name}.blf", msgs)
    out = tmp_path / "out"
    res = ddk("ingest", "--logs", log.parent, "--out", out, "--params", _params(tmp_path, profile))
    rep = json.loads((out / "report.json").read_text()) if res.code == 0 else None
    return res, rep, log


def _copy(m: can.Message, **kw) -> can.Message:
    base = {"timestamp": m.timestamp, "arbitration_id": m.arbitration_id, "is_extended_id": m.is_extended_id, "data": bytes(m.data), "channel": 0}
    return can.Message(**{**base, **kw})


def _accounted(rep: dict) -> None:
    for log in [*rep["logs"], rep["total"]]:
        assert log["frames_read"] == log["frames_decoded"] + sum(log["rejected"].values()), log


def _in_dbc_range(df: pd.DataFrame) -> None:
    """What a written row can hold if every sample came from a value inside its DBC range (cantools' ranges)."""
    db = cantools.database.load_file(str(DBC))
    assert isinstance(db, cantools.database.can.Database)
    throttle = db.get_message_by_name("Pedal_Status").get_signal_by_name("Throttle")
    brake = db.get_message_by_name("Brake_Status").get_signal_by_name("BrakePressure")
    vx = db.get_message_by_name("INS_Velocity").get_signal_by_name("VelForward")
    assert throttle.maximum is not None and brake.maximum is not None and vx.minimum is not None and vx.maximum is not None
    # pedal = throttle / throttle_full - brake / brake_full (profile params 100, 100)
    assert df["pedal"].max() <= throttle.maximum / 100.0 + 1e-9 and df["pedal"].min() >= -brake.maximum / 100.0 - 1e-9
    assert df["vx"].abs().max() <= max(abs(vx.minimum), abs(vx.maximum)) + 1e-9


# ---------------------------------------------------------------- case 1: all-0xFF payloads


def test_an_all_ones_blf_is_an_error_naming_the_file_and_the_range(tmp_path: Path, messages) -> None:
    """Every payload 0xFF: Heading decodes to 655.35 deg (DBC 0..360) in every frame, so no heading is left."""
    res, _, log = _ingest(tmp_path, [_copy(m, data=b"\xff" * len(m.data)) for m in messages])
    clean_error(res, log, "INS_Heading.Heading", "out_of_range")


def test_a_stretch_of_all_ones_is_rejected_counted_and_never_written(tmp_path: Path, messages) -> None:
    t0 = messages[0].timestamp
    hit = [m for m in messages if STRETCH[0] <= m.timestamp - t0 < STRETCH[1] and _name(m) in ONES]
    damaged = [_copy(m, data=b"\xff" * len(m.data)) if m in hit else m for m in messages]
    res, rep, _ = _ingest(tmp_path, damaged)
    assert res.code == 0, res.describe()
    assert rep is not None
    _accounted(rep)
    tot = rep["total"]
    assert tot["rejected"]["out_of_range"] == len(hit)
    want = {n: sum(_name(m) == n for m in hit) for n in ONES}
    assert {n: tot["rejected_by_message"][n]["out_of_range"] for n in ONES} == want
    assert set(tot["rejected_by_signal"]) == {"INS_Heading.Heading", "Pedal_Status.Throttle", "Brake_Status.BrakePressure"}
    df = pd.read_parquet(tmp_path / "out" / "drive.parquet")
    _in_dbc_range(df)
    step = np.diff(df["t"].to_numpy()) < 0.021  # neighbouring grid points
    assert np.all(np.abs(np.diff(df["yaw"].to_numpy()))[step] < 0.02)  # the circle turns 0.005 rad a step; no 655.35 deg heading between
    assert not ((df["t"] - messages[0].timestamp).between(STRETCH[0] + 0.1, STRETCH[1] - 0.1)).any()  # nothing made up in the stretch


def test_a_profile_widens_or_drops_the_check_per_signal(tmp_path: Path, messages) -> None:
    t0 = messages[0].timestamp
    hit = [m for m in messages if STRETCH[0] <= m.timestamp - t0 < STRETCH[1] and _name(m) == "Pedal_Status"]
    damaged = [_copy(m, data=b"\xff" * len(m.data)) if m in hit else m for m in messages]
    raw = yaml.safe_load(PROFILE.read_text())
    raw["messages"] = {"Pedal_Status": {"signals": {"Throttle": {"range": [0, 130]}}}}
    wide = tmp_path / "wide.yaml"
    wide.write_text(yaml.safe_dump(raw))
    res, rep, _ = _ingest(tmp_path, damaged, wide)
    assert res.code == 0 and rep is not None, res.describe()
    assert rep["total"]["rejected"]["out_of_range"] == 0  # 127.5 % lies inside [0, 130]
    raw["messages"] = {"Pedal_Status": {"signals": {"Throttle": {"check": False}}}}
    wide.write_text(yaml.safe_dump(raw))
    res, rep, _ = _ingest(tmp_path, damaged, wide)
    assert res.code == 0 and rep is not None, res.describe()
    assert rep["total"]["rejected"]["out_of_range"] == 0
    assert pd.read_parquet(tmp_path / "out" / "drive.parquet")["pedal"].max() == 1.0  # 127.5 % taken, as the profile asks (the transform clips at 1)
    raw["messages"] = {"Pedal_Status": {"signals": {"Throtle": {"check": False}}}}
    wide.write_text(yaml.safe_dump(raw))
    res, _, _ = _ingest(tmp_path, damaged, wide)
    clean_error(res, wide, "Throtle", "not in message Pedal_Status")


# ---------------------------------------------------------------- case 2: one time, two payloads


def test_two_payloads_at_one_time_are_both_rejected_and_one_payload_twice_is_a_duplicate(tmp_path: Path, messages) -> None:
    pos = [m for m in messages if _name(m) == "INS_Position"]
    clash, twin = pos[20:200:10], pos[25:200:10]
    out: list[can.Message] = []
    for m in messages:
        out.append(m)
        if m in clash:  # the same time, the latitude 0.001 deg (111 m) off
            d = bytearray(m.data)
            d[0] ^= 0x10
            out.append(_copy(m, data=bytes(d)))
        elif m in twin:
            out.append(_copy(m))
    res, rep, _ = _ingest(tmp_path, out)
    assert res.code == 0, res.describe()
    assert rep is not None
    _accounted(rep)
    assert rep["total"]["rejected"]["conflicting_duplicate"] == 2 * len(clash)
    assert rep["total"]["rejected"]["duplicate"] == len(twin)
    assert rep["total"]["rejected_by_message"]["INS_Position"] == {"conflicting_duplicate": 2 * len(clash), "duplicate": len(twin)}
    res0, _, _ = _ingest(tmp_path / "clean", messages)
    assert res0.code == 0, res0.describe()
    got = pd.read_parquet(tmp_path / "out" / "drive.parquet")
    want = pd.read_parquet(tmp_path / "clean" / "out" / "drive.parquet")
    both = got.merge(want, on="t", suffixes=("", "_clean"))
    assert len(both) >= 0.95 * len(want)
    # neither payload of a clash is used: x and y follow the clean drive (a 10 ms sample bridged), never 111 m off
    assert np.abs(both["y"] - both["y_clean"]).max() < 0.05 and np.abs(both["x"] - both["x_clean"]).max() < 0.05


# ---------------------------------------------------------------- case 3: a clock that does not advance


def test_a_blf_whose_timestamps_are_all_zero_is_an_error_naming_it(tmp_path: Path, messages) -> None:
    res, _, log = _ingest(tmp_path, [_copy(m, timestamp=0.0) for m in messages])
    clean_error(res, log, "timestamps do not advance", str(len(messages)))


# ---------------------------------------------------------------- batch == stream


def test_held_back_frames_make_every_chunking_give_the_batch_answer(messages) -> None:
    """A twin split across chunks is judged with its pair: FrameScreen's answer equals one batch's, for every cut."""
    db = load_dbc(DBC)
    prof = profile_from_dict(yaml.safe_load(PROFILE.read_text()), "p.yaml")
    plan = compile_plan(db, prof.can_signals(), prof)
    msgs = list(messages[:300])
    rng = np.random.default_rng(3)
    extra = []
    for i in rng.choice(len(msgs), 40, replace=False):
        m = msgs[int(i)]
        d = bytearray(m.data)
        if rng.random() < 0.5:
            d[0] ^= 1
        extra.append((int(i), _copy(m, data=bytes(d))))
    for i, m in sorted(extra, reverse=True):
        msgs.insert(i + 1, m)
    frames = from_messages(msgs)
    whole = screen_frames(frames, plan, 1.0)
    assert whole.counts()["conflicting_duplicate"] > 0 and whole.counts()["duplicate"] > 0
    for cut in (1, 2, 7, 50):
        fs = FrameScreen(plan, 1.0)
        reasons = [scr.reason for _, scr in fs.run(frames.chunks(cut))]
        assert np.array_equal(np.concatenate(reasons), whole.reason), cut
    dec = decode_frames(frames, plan, whole.accepted, whole.code)
    assert sum(len(ms.t) for ms in dec.values()) == int(whole.accepted.sum())


def _name(m: can.Message) -> str:
    return {
        256: "INS_Position",
        257: "INS_Heading",
        258: "INS_Velocity",
        512: "ESC_Dynamics",
        513: "SAS_Status",
        768: "Pedal_Status",
        769: "Brake_Status",
    }[m.arbitration_id]
