"""Property (issue 20): whatever damage a log takes, every frame read is accounted for and no decoded value lies
outside its DBC range.

hypothesis damages a known drive (tests.helpers.drive): payload bytes and bits flipped, payloads set to all 0xFF,
frames repeated at their time with a changed payload (or unchanged), timestamps set to 0, and feeds it to the
gridder in chunks of a drawn size. Oracles: the frame count the test built; the ranges cantools reads from the DBC.
"""

from __future__ import annotations

import can
import cantools
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.decode.messages import decode_frames
from pipeline.decode.plan import compile_plan, load_dbc
from pipeline.decode.screening import FrameScreen
from pipeline.grid.gridding import CanGridder
from pipeline.profile.load import profile_from_dict
from pipeline.readers.frames import from_messages
from tests.helpers.drive import DBC, PROFILE, make_drive

DAMAGES = ("flip_bit", "flip_byte", "all_ones", "clash", "twin", "zero_time")


@pytest.fixture(scope="module")
def setup():
    db = load_dbc(DBC)
    prof = profile_from_dict(yaml.safe_load(PROFILE.read_text()), "p.yaml")
    plan = compile_plan(db, prof.can_signals(), prof)
    cdb = cantools.database.load_file(str(DBC))
    assert isinstance(cdb, cantools.database.can.Database)
    ranges = {(m.name, s.name): (s.minimum, s.maximum, abs(s.scale) / 2) for m in cdb.messages for s in m.signals}
    return prof, plan, ranges, make_drive(0.6, seed=2).messages


def _damaged(msgs: list[can.Message], edits: list[tuple[str, int, int]]) -> list[can.Message]:
    out = [can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=False, channel=0) for m in msgs]
    extra: list[tuple[int, can.Message]] = []
    for how, i, k in edits:
        m = out[i % len(out)]
        d = bytearray(m.data)
        if how == "flip_bit":
            d[k % len(d)] ^= 1 << (k % 8)
        elif how == "flip_byte":
            d[k % len(d)] ^= 0xFF
        elif how == "all_ones":
            d[:] = b"\xff" * len(d)
        elif how == "zero_time":
            m.timestamp = 0.0
            continue
        if how in ("clash", "twin"):
            if how == "clash":
                d[k % len(d)] ^= 1 << (k % 8)
            extra.append((i % len(out), can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=bytes(d), channel=0)))
        else:
            m.data = d
    for i, m in sorted(extra, key=lambda e: -e[0]):
        out.insert(i + 1, m)
    return out


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(
    edits=st.lists(st.tuples(st.sampled_from(DAMAGES), st.integers(0, 10**6), st.integers(0, 63)), min_size=1, max_size=30),
    chunk=st.sampled_from([5, 64, 10**6]),
)
def test_every_frame_is_accounted_for_and_no_value_leaves_its_range(setup, edits, chunk) -> None:
    prof, plan, ranges, msgs = setup
    frames = from_messages(_damaged(msgs, edits))
    n = len(frames)
    assert n == len(msgs) + sum(h in ("clash", "twin") for h, _, _ in edits)

    cg = CanGridder(prof, plan, backjump=1.0)
    for part in frames.chunks(chunk):
        cg.push(part)
    cg.finish()
    s = cg.summary()
    assert s["frames_read"] == n == s["frames_decoded"] + sum(s["rejected"].values())
    assert sum(sum(v.values()) for v in s["rejected_by_message"].values()) - s["warnings"].get("long_payload", 0) == sum(s["rejected"].values())

    decoded = 0
    for batch, scr in FrameScreen(plan, 1.0).run(frames.chunks(chunk)):
        for name, ms in decode_frames(batch, plan, scr.accepted, scr.code).items():
            decoded += len(ms.t)
            for sig, v in ms.signals.items():
                lo, hi, tol = ranges[(name, sig)]
                v = v[np.isfinite(v)]
                assert lo is None or (v >= lo - tol - 1e-9).all(), (name, sig, v.min())
                assert hi is None or (v <= hi + tol + 1e-9).all(), (name, sig, v.max())
            # one time, one value: no two decoded frames of a message share a time
            assert len(np.unique(ms.t)) == len(ms.t) or _epochs(scr, ms.rows) > 1, name
    assert decoded == s["frames_decoded"]


def _epochs(scr, rows: np.ndarray) -> int:
    return len(np.unique(scr.epoch[rows]))
