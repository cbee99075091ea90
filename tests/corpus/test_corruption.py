"""Damaged CAN logs of every format, through the real `ddk ingest` (issue 10, the corpus; issue 20: one outcome each).

Each kind of damage is placed where it does one thing to the file format, so each case has the one outcome that damage
calls for (the bad-input rule: a file that cannot be read as its format is a clean error, exit 2, one line naming the
file and what broke; a file that is partly bad runs, every dropped frame counted by reason):

- BLF cut anywhere: the header's file size disagrees with the file: clean error `truncated BLF` (`allow_truncated`
  is off by default; it would keep the readable part).
- BLF bit flip inside a container's compressed bytes: zlib's check fails, nothing of the container can be trusted:
  clean error `corrupt BLF`.
- BLF bit flip in a container header field the reader needs (signature, object type, compression method) of a middle
  container: clean error `corrupt BLF`. A flipped type or compression method, in a middle container or the LAST one
  (which python-can would skip as an unknown object, its frames lost): `corrupt BLF: damaged log container at byte N`
  naming that container (the rule in `pipeline.readers.can_log.blf_container_problem`: a 16-byte container header with
  another type, or a compression method BLF does not define).
- BLF bit flip in a container header field nothing reads (object version, declared uncompressed size): same frames,
  same rows, nothing rejected.
- Text log (ASC, candump, TRC) cut inside a frame's payload: the frames before are read, the cut frame holds fewer
  bytes than its DBC length: exit 0, exactly one `wrong_length`.
- Text log with a payload digit flipped into a non-hex character: the line is no frame of its format: clean error
  naming the line.
- A payload bit flipped on the bus (every format, written through python-can's writer): Pedal_Status.Throttle's top
  bit set where that takes it past its DBC maximum: exit 0, exactly one `out_of_range`, on that signal.

Runs are also local: rows at grid times both runs have equal the undamaged log's except near the damage. The oracle is
the same log ingested undamaged; every frame read is accounted for (tests/corpus/conftest.py). Seeded: every run
tries the same cases.
"""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import can
import numpy as np
import pandas as pd
import pytest
import yaml

from tests.helpers.cli import Outcome, clean_error, ddk
from tests.helpers.drive import DBC, PROFILE, make_drive, write_log

TEXT = ("asc", "log", "trc")
FORMATS = ("blf", *TEXT)
CUTS = (0.05, 0.5, 0.93)  # truncations, as fractions of the file
FLIPS = 4  # seeded flips per format and kind
LOCAL_ROWS = 25  # rows (0.5 s) a damaged frame may change: interpolation reaches one message period either side
CONTAINER = 4096  # bytes of objects per BLF container: a 3 s drive in 25 containers, so one can be damaged alone
# a frame line's payload (the hex bytes), per text format as python-can writes it
PAYLOAD = {"asc": rb" d \d+ ((?:[0-9A-F]{2} ?)+)", "log": rb"#([0-9A-F]+)", "trc": rb"Rx -  \d+    ((?:[0-9A-F]{2} ?)+)"}
# BLF object header (python-can's OBJ_HEADER_BASE_STRUCT + the log container's method): field -> byte offset
CONTAINER_FIELD = {"signature": 0, "version": 6, "object type": 12, "compression method": 16, "declared size": 24}

CUT_BLF = "CAN log: a BLF cut anywhere -> ingest"
FLIP_ZLIB = "CAN log: a bit flip in a BLF container's compressed bytes -> ingest"
FLIP_HEADER = "CAN log: a bit flip in a field of a middle BLF container's header the reader needs -> ingest"
FLIP_LAST = "CAN log: a bit flip in the type or compression of the last BLF container -> ingest"
FLIP_UNUSED = "CAN log: a bit flip in a BLF container header field nothing reads -> ingest"
CUT_TEXT = "CAN log: a text log (ASC, candump, TRC) cut inside a frame's payload -> ingest"
FLIP_HEX = "CAN log: a text log's payload digit flipped into a non-hex character -> ingest"
FLIP_RANGE = "CAN log: a payload bit flipped past the signal's DBC range (every format) -> ingest"


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[bytes, pd.DataFrame, Path]]:
    """Per format: the log's bytes, its clean ingest, and the params file (BLF: in small containers)."""
    root = tmp_path_factory.mktemp("corpus")
    params = root / "params.yaml"
    params.write_text(yaml.safe_dump({"ingest": {"workers": 1, "dbc": str(DBC), "profile": str(PROFILE)}}))
    out = {}
    for fmt in FORMATS:
        log = write(root / fmt / f"drive.{fmt}", messages())
        res = ddk("ingest", "--logs", log, "--out", root / f"out_{fmt}", "--params", params)
        assert res.code == 0, res.describe()
        out[fmt] = (log.read_bytes(), pd.read_parquet(root / f"out_{fmt}" / "drive.parquet"), params)
    return out


def messages() -> list[can.Message]:
    return make_drive(3.0, seed=5).messages


def write(path: Path, msgs: list[can.Message]) -> Path:
    if path.suffix != ".blf":
        return write_log(path, msgs)
    path.parent.mkdir(parents=True, exist_ok=True)
    with can.BLFWriter(str(path), max_container_size=CONTAINER) as w:
        for m in msgs:
            w.on_message_received(m)
    return path


def containers(data: bytes) -> list[int]:
    """Byte offsets of a BLF's top-level objects (its log containers), walked from the file header's size."""
    (at,) = struct.unpack_from("<I", data, 4)
    out = []
    while at + 16 <= len(data):
        out.append(at)
        (size,) = struct.unpack_from("<I", data, at + 8)
        at += size + size % 4
    return out


def payload_line(data: bytes, fmt: str, where: float) -> tuple[int, re.Match[bytes], int]:
    """The text log's frame line at or after fraction `where`: (its start, its payload match, its 1-based line number)."""
    at = data.rfind(b"\n", 0, int(where * len(data))) + 1
    while True:
        end = data.find(b"\n", at)
        if (m := re.search(PAYLOAD[fmt], data[at:end])) is not None:
            return at, m, data.count(b"\n", 0, at) + 1
        at = end + 1


def cases() -> list[pytest.ParameterSet]:
    rng = np.random.default_rng(20261216)
    out = [pytest.param("blf", "cut", c, marks=pytest.mark.corpus(CUT_BLF, "clean error")) for c in CUTS]
    out += [pytest.param("blf", "flip_zlib", float(rng.uniform(0, 1)), marks=pytest.mark.corpus(FLIP_ZLIB, "clean error")) for _ in range(FLIPS)]
    out += [
        pytest.param("blf", f"flip_middle:{f}", float(b), marks=pytest.mark.corpus(FLIP_HEADER, "clean error"))
        for f, b in (("signature", 1), ("object type", 0), ("object type", 3), ("compression method", 0))
    ]
    out += [
        pytest.param("blf", f"flip_last:{f}", 0.0, marks=pytest.mark.corpus(FLIP_LAST, "clean error")) for f in ("object type", "compression method")
    ]
    out += [
        pytest.param("blf", f"flip_middle:{f}", float(b), marks=pytest.mark.corpus(FLIP_UNUSED, "run, same data"))
        for f, b in (("version", 0), ("declared size", 5))
    ]
    out += [pytest.param(fmt, "cut_payload", c, marks=pytest.mark.corpus(CUT_TEXT, "run, rejects counted")) for fmt in TEXT for c in CUTS]
    out += [
        pytest.param(fmt, "flip_hex", float(rng.uniform(0.02, 0.98)), marks=pytest.mark.corpus(FLIP_HEX, "clean error"))
        for fmt in TEXT
        for _ in range(FLIPS)
    ]
    out += [
        pytest.param(fmt, "flip_range", float(w), marks=pytest.mark.corpus(FLIP_RANGE, "run, rejects counted")) for fmt in FORMATS for w in (0.1, 0.4)
    ]
    return out


def damaged(fmt: str, data: bytes, how: str, where: float, tmp: Path) -> tuple[bytes, int | None]:
    """The damaged file, and for a text log the 1-based number of the line damaged (None where no line is meant)."""
    if how == "cut":
        return data[: int(where * len(data))], None
    b = bytearray(data)
    if how == "flip_zlib":  # a byte of a container's compressed stream: past its 32-byte header, before its padding
        at = containers(data)
        c = at[int(where * len(at))]
        (size,) = struct.unpack_from("<I", data, c + 8)
        pos = c + 32 + int((where * 1e3) % 1 * (size - 32))
        b[pos] ^= 1 << (int(where * 1e6) % 8)
        return bytes(b), None
    if how.startswith(("flip_middle:", "flip_last:")):
        at = containers(data)
        c = at[len(at) // 2] if how.startswith("flip_middle:") else at[-1]
        b[c + CONTAINER_FIELD[how.split(":", 1)[1]]] ^= 1 << int(where)
        return bytes(b), None
    if how == "cut_payload":  # after the first payload byte: every message of the DBC is at least 2 bytes long
        start, m, line = payload_line(data, fmt, where)
        return data[: start + m.start(1) + 2], line
    if how == "flip_hex":  # a decimal digit of a payload -> 'p'..'y' (bit 6): no hex digit, no other field moves
        start, m, line = payload_line(data, fmt, where)
        digit = next(i for i in range(m.start(1), m.end(1)) if chr(data[start + i]).isdigit())
        b[start + digit] ^= 0x40
        return bytes(b), line
    assert how == "flip_range", how
    return write(tmp / f"bus.{fmt}", flipped_throttle(where)).read_bytes(), None


def flipped_throttle(where: float) -> list[can.Message]:
    """The drive with Pedal_Status.Throttle's top bit (byte 0, bit 7) set in one frame (at or after fraction `where`)
    whose raw value is 73..127: then 146..255 raw, 73..127.5 %, past the DBC's 100 % by more than half a step."""
    import cantools

    msgs = messages()
    db = cantools.database.load_file(str(DBC))
    assert isinstance(db, cantools.database.can.Database)  # a DBC (load_file's type also allows a CDD)
    pedal = db.get_message_by_name("Pedal_Status").frame_id
    k = next(i for i in range(int(where * len(msgs)), len(msgs)) if msgs[i].arbitration_id == pedal and 72 < msgs[i].data[0] < 128)
    m = msgs[k]
    data = bytearray(m.data)
    data[0] |= 0x80
    msgs[k] = can.Message(
        timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=m.is_extended_id, data=bytes(data), channel=m.channel
    )
    return msgs


def _local(got: pd.DataFrame, want: pd.DataFrame) -> None:
    """Rows at grid times both runs have are equal, except at most LOCAL_ROWS of them."""
    both = got.merge(want, on="t", suffixes=("", "_clean"))
    assert len(both) > 0
    chans = [c for c in want.columns if c not in ("t", "segment")]
    differ = np.zeros(len(both), bool)
    for c in chans:
        differ |= ~np.isclose(both[c].to_numpy(), both[f"{c}_clean"].to_numpy(), rtol=0, atol=1e-9, equal_nan=True)
    assert int(differ.sum()) <= LOCAL_ROWS, (int(differ.sum()), len(both))


def _rejected(out: Path) -> tuple[dict, dict]:
    """The one log's report record and its non-zero reject counts."""
    (log,) = json.loads((out / "report.json").read_text())["logs"]
    return log, {k: v for k, v in log["rejected"].items() if v}


def _frames(data: bytes, fmt: str) -> int:
    """Frame lines in a text log, a cut last one included."""
    return len(re.findall(PAYLOAD[fmt], data))


@pytest.mark.parametrize("fmt, how, where", cases(), ids=lambda v: f"{v:.3f}" if isinstance(v, float) else str(v).replace(" ", "_"))
def test_a_damaged_log_has_the_one_outcome_its_damage_calls_for(
    tmp_path: Path, clean, outcome, declared: str, fmt: str, how: str, where: float
) -> None:
    data, want, params = clean[fmt]
    log = tmp_path / "logs" / f"drive.{fmt}"
    log.parent.mkdir()
    bad, line = damaged(fmt, data, how, where, tmp_path)
    assert bad != data
    log.write_bytes(bad)
    out = tmp_path / "out"
    res = ddk("ingest", "--logs", log.parent, "--out", out, "--params", params)
    if declared == "clean error":
        words = {"cut": ("truncated BLF", f"file has {len(bad)}"), "flip_hex": (f"line {line}:",)}.get(how, ("corrupt BLF",))
        if how in ("flip_last:object type", "flip_last:compression method", "flip_middle:object type", "flip_middle:compression method"):
            at = containers(data)
            words = (f"corrupt BLF: damaged log container at byte {at[-1] if how.startswith('flip_last') else at[len(at) // 2]}: ",)
        clean_error(res, log, *words)
        return outcome("clean error", res)
    _ran(res)
    rec, rejected = _rejected(out)
    got = pd.read_parquet(out / "drive.parquet")
    if declared == "run, same data":  # a field nothing reads: the same frames, the same rows
        assert rejected == {} and rec["frames_read"] == len(messages()), (rejected, rec["frames_read"])
        pd.testing.assert_frame_equal(got, want)
        return outcome("run, same data", res)
    if how == "cut_payload":  # every whole frame before the cut read, the cut one counted
        assert rejected == {"wrong_length": 1} and rec["frames_read"] == _frames(bad, fmt), (rejected, rec["frames_read"])
    else:
        assert how == "flip_range", how
        assert rejected == {"out_of_range": 1} and rec["frames_read"] == len(messages()), (rejected, rec["frames_read"])
        assert rec["rejected_by_signal"] == {"Pedal_Status.Throttle": {"out_of_range": 1}}, rec["rejected_by_signal"]
    _local(got, want)
    return outcome("run, rejects counted", res)


def _ran(res: Outcome) -> None:
    assert res.code == 0, res.describe()
    assert res.exception is None or isinstance(res.exception, SystemExit), res.describe()
