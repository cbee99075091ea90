"""Vectorised decode == cantools decode_message, frame for frame; screening counts each reason."""

from __future__ import annotations

import can
import numpy as np
import pytest

from pipeline.decode.messages import decode_frames
from pipeline.decode.plan import compile_plan, load_dbc
from pipeline.decode.screening import REASONS, screen_frames
from pipeline.errors import DbcError
from pipeline.readers.frames import concat, from_messages
from tests.helpers.drive import DBC


@pytest.fixture(scope="module")
def db():
    return load_dbc(DBC)


def _random_frames(db, n: int, seed: int) -> list[can.Message]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        m = db.messages[int(rng.integers(len(db.messages)))]
        data = bytearray(rng.integers(0, 256, m.length, dtype=np.uint8).tobytes())
        if m.name == "Mux_Diag":
            data[0] %= 2  # cantools refuses pages the DBC does not define
        out.append(can.Message(timestamp=1000.0 + i * 1e-3, arbitration_id=m.frame_id, is_extended_id=m.is_extended_frame, data=data))
    return out


@pytest.mark.parametrize("few", [16, 0])  # frames picked out message by message, or grouped by one sort
@pytest.mark.parametrize("seed", [0, 1])
def test_decode_matches_cantools_frame_for_frame(db, seed, few, monkeypatch):
    monkeypatch.setattr("pipeline.decode.messages.FEW_MESSAGES", few)
    msgs = _random_frames(db, 3000, seed)
    plan = compile_plan(db)  # every signal: Intel/Motorola, signed, float, multiplexed, extended ID
    frames = from_messages(msgs)
    dec = decode_frames(frames, plan)
    checked = 0
    for name, ms in dec.items():
        for k, row in enumerate(ms.rows):
            ref = db.decode_message(msgs[row].arbitration_id, msgs[row].data, decode_choices=False)
            for sig, v in ms.signals.items():
                if sig in ref:
                    assert v[k] == pytest.approx(float(ref[sig]), rel=1e-12, abs=1e-9, nan_ok=True), (name, sig, row)
                    checked += 1
                else:  # a multiplexed signal on another page
                    assert np.isnan(v[k]), (name, sig, row)
    assert checked > 3000 * 2


def test_decode_only_planned_signals(db):
    plan = compile_plan(db, {"Mux_Diag": ["TempB"]})
    names = [s.name for s in plan.by_id[0x400].signals]
    assert names == ["Page", "TempB"]  # the selector comes along, first
    assert plan.by_id[0x100].signals == ()


def _msg(t, fid, data, **kw):
    return can.Message(timestamp=t, arbitration_id=fid, data=bytes(data), **{"is_extended_id": False, **kw})


def test_screen_counts_every_reason(db):
    plan = compile_plan(db)
    ok8 = [1, 2, 3, 4, 5, 6, 7, 8]
    msgs = [
        _msg(10.00, 0x100, ok8),
        _msg(10.01, 0x100, ok8),
        _msg(10.01, 0x100, ok8),  # duplicate of the previous 0x100
        _msg(10.015, 0x100, [9] * 8),  # one time, two payloads: both conflict
        _msg(10.015, 0x100, [7] * 8),
        _msg(10.02, 0x7FF, ok8),  # unknown id
        _msg(10.02, 0x201, ok8[:3]),  # SAS_Status is 4 bytes: wrong length
        _msg(10.02, 0x201, ok8),  # longer than the DBC says: decoded from the prefix, counted as long_payload
        can.Message(timestamp=10.03, is_error_frame=True),
        _msg(10.03, 0x101, [], is_remote_frame=True, dlc=4),
        _msg(10.005, 0x102, ok8),  # 25 ms back: out of order
        _msg(10.04, 0x102, ok8),
        _msg(5.0, 0x102, ok8),  # 5 s back: a new epoch, accepted
        _msg(5.01, 0x102, ok8),
    ]
    s = screen_frames(from_messages(msgs), plan, backjump=1.0)
    assert {k: v for k, v in s.counts().items() if v} == {
        "error_frame": 1,
        "remote_frame": 1,
        "unknown_id": 1,
        "wrong_length": 1,
        "out_of_order": 1,
        "duplicate": 1,
        "conflicting_duplicate": 2,
    }
    assert int(s.accepted.sum()) + sum(s.counts().values()) == len(msgs)
    assert list(s.epoch) == [0] * 12 + [1, 1]
    assert list(np.flatnonzero(~s.accepted)) == [2, 3, 4, 5, 6, 8, 9, 10] and list(np.flatnonzero(s.long_payload)) == [7]


def test_screen_streaming_equals_batch(db):
    """Screening chunk by chunk with the carried state gives the batch answer (streaming replay)."""
    plan = compile_plan(db)
    msgs = _random_frames(db, 600, 3)
    rng = np.random.default_rng(4)
    for i in rng.choice(len(msgs) - 1, 40, replace=False):  # duplicates and reorderings
        msgs[i + 1] = msgs[i] if i % 2 else _msg(msgs[i].timestamp - 0.01, msgs[i + 1].arbitration_id, msgs[i + 1].data)
    msgs[300:] = [_msg(m.timestamp - 100.0, m.arbitration_id, m.data, is_extended_id=m.is_extended_id) for m in msgs[300:]]
    whole = from_messages(msgs)
    batch = screen_frames(whole, plan, 1.0)
    state, reasons, epochs = None, [], []
    for a in range(0, len(msgs), 37):
        part = screen_frames(from_messages(msgs[a : a + 37]), plan, 1.0, state)
        state = part.state
        reasons.append(part.reason)
        epochs.append(part.epoch)
    assert np.array_equal(np.concatenate(reasons), batch.reason)
    assert np.array_equal(np.concatenate(epochs), batch.epoch)
    assert batch.counts()["duplicate"] > 0 and batch.counts()["out_of_order"] > 0 and batch.epoch.max() == 1
    # decoding is per frame, so decoding the chunks equals decoding the batch
    chunks = [from_messages(msgs[a : a + 37]) for a in range(0, len(msgs), 37)]
    d1 = decode_frames(concat(chunks), plan, batch.accepted)
    d2 = decode_frames(whole, plan, batch.accepted)
    for name in d1:
        for sig in d1[name].signals:
            assert np.array_equal(d1[name].signals[sig], d2[name].signals[sig], equal_nan=True)


def test_bad_dbc_is_one_line_error(tmp_path):
    bad = tmp_path / "bad.dbc"
    bad.write_text('VERSION ""\nBO_ 256 Broken: 8 X\n SG_ Sig : 0|99@1+ (1,0) [0|1] "" X\nthis is not dbc\n')
    with pytest.raises(DbcError) as e:
        load_dbc(bad)
    assert str(bad) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(DbcError, match="not found"):
        load_dbc(tmp_path / "missing.dbc")
    assert REASONS[0] == "bad_timestamp" and REASONS[-4:] == ("bad_checksum", "counter_skip", "not_available", "out_of_range")
