"""Property: the vectorised decoder equals cantools on random DBC signals and random frames (issue 10, item 8).

hypothesis draws a message (standard or extended ID, classic length 1..8 or an FD length up to 64 bytes) with up
to five non-overlapping signals (Intel or Motorola byte order, signed or unsigned, 1..64 bits, IEEE float32/64,
scale and offset, any start bit that fits), writes it as a DBC file, loads it with the pipeline's `load_dbc`
(cantools, strict), and decodes random payloads with `compile_plan` + `decode_frames`. Oracle: cantools'
`decode_message(..., decode_choices=False)` of each frame, signal for signal.
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.decode.messages import decode_frames
from pipeline.decode.plan import compile_plan, load_dbc
from pipeline.readers.frames import from_messages

FD_LENGTHS = (12, 16, 20, 24, 32, 48, 64)
SCALES = (1, 0.1, 0.01, 0.001, 0.5, 2, 0.25, -1, 1e-7, 3.0517578125e-05, 0.0625)
OFFSETS = (0, -40, 100, -0.5, 273.15, -32768, 1e-3)


def bits_of(start: int, length: int, little: bool) -> list[int] | None:
    """The payload bits (DBC numbering: byte * 8 + bit, bit 0 the LSB) a signal covers, LSB first for Intel; None if
    the Motorola sawtooth walks off the payload's start."""
    if little:
        return list(range(start, start + length))
    out, pos = [], start
    for _ in range(length):
        if pos < 0:
            return None
        out.append(pos)
        pos = pos - 1 if pos % 8 else pos + 15
    return out


@st.composite
def messages(draw: st.DrawFn) -> tuple[str, dict]:
    fd = draw(st.booleans())
    length = draw(st.sampled_from(FD_LENGTHS)) if fd else draw(st.integers(1, 8))
    extended = draw(st.booleans())
    frame_id = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    used: set[int] = set()
    sigs = []
    for i in range(draw(st.integers(1, 5))):
        kind = draw(st.sampled_from(("int", "int", "int", "float")))
        little = draw(st.booleans())
        if kind == "float":
            size = draw(st.sampled_from((32, 64)))
            signed = True
        else:
            top = min(64, 8 * length)
            size = draw(st.integers(1, top) | st.integers(max(1, top - 8), top))  # long signals often: the 9-byte spans
            signed = size > 1 and draw(st.booleans())
        start = draw(st.integers(0, 8 * length - 1))
        bits = bits_of(start, size, little)
        if bits is None or max(bits) >= 8 * length or used & set(bits):
            continue  # does not fit, or overlaps a signal drawn before
        used |= set(bits)
        scale = 1 if kind == "float" else draw(st.sampled_from(SCALES))
        offset = 0 if kind == "float" else draw(st.sampled_from(OFFSETS))
        sigs.append(
            {
                "name": f"S{i}",
                "start": start,
                "size": size,
                "little": little,
                "signed": signed,
                "float": kind == "float",
                "scale": scale,
                "offset": offset,
            }
        )
    if not sigs:
        sigs.append({"name": "S9", "start": 0, "size": 1, "little": True, "signed": False, "float": False, "scale": 1, "offset": 0})
    lines = ['VERSION ""', "", "NS_ :", "", "BS_:", "", "BU_: ECU", ""]
    dbc_id = frame_id | (0x80000000 if extended else 0)
    lines.append(f"BO_ {dbc_id} M: {length} ECU")
    for s in sigs:
        order, sign = ("1" if s["little"] else "0"), ("-" if s["signed"] else "+")
        lines.append(f' SG_ {s["name"]} : {s["start"]}|{s["size"]}@{order}{sign} ({s["scale"]!r},{s["offset"]!r}) [0|0] "" ECU')
    lines.append("")
    lines += [f"SIG_VALTYPE_ {dbc_id} {s['name']} : {1 if s['size'] == 32 else 2};" for s in sigs if s["float"]]
    if fd:
        lines += [
            'BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","StandardCAN_FD","ExtendedCAN_FD";',
            'BA_DEF_DEF_ "VFrameFormat" "StandardCAN";',
        ]
        lines.append(f'BA_ "VFrameFormat" BO_ {dbc_id} {3 if extended else 2};')
    msg = {"id": frame_id, "extended": extended, "length": length, "fd": fd}
    return "\n".join(lines) + "\n", msg


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(spec=messages(), seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40))
def test_decoder_equals_cantools_on_random_signals_and_frames(tmp_path: Path, spec: tuple[str, dict], seed: int, n: int) -> None:
    text, m = spec
    path = tmp_path / "random.dbc"
    path.write_text(text)
    db = load_dbc(path)
    (cm,) = db.messages
    assert (cm.frame_id, cm.is_extended_frame, cm.length) == (m["id"], m["extended"], m["length"])
    rng = np.random.default_rng(seed)
    payloads = [bytes(rng.integers(0, 256, m["length"], dtype=np.uint8)) for _ in range(n)]
    if n > 2:  # the extremes of every bit pattern too
        payloads[0], payloads[1] = b"\x00" * m["length"], b"\xff" * m["length"]
    frames = [
        can.Message(timestamp=100.0 + 0.01 * i, arbitration_id=m["id"], is_extended_id=m["extended"], is_fd=m["fd"], data=p)
        for i, p in enumerate(payloads)
    ]
    dec = decode_frames(from_messages(frames), compile_plan(db))
    (ms,) = dec.values()
    assert ms.rows.tolist() == list(range(n))
    for k, f in enumerate(frames):
        ref = db.decode_message(f.arbitration_id, f.data, decode_choices=False, force_extended_id=m["extended"])
        assert set(ref) == set(ms.signals)
        for name, v in ms.signals.items():
            want = float(ref[name])
            assert v[k] == pytest.approx(want, rel=1e-12, abs=1e-9, nan_ok=True), (name, k, f.data.hex(), text)
