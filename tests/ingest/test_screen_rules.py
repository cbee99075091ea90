"""Screening with a profile's frame rules: bus, direction, extended ID, length, timestamps, checksums, counters.

Oracles: cantools decodes every accepted frame (looked up by (ID, extended) in the
DBC, independently of the plan); the reason of every frame is computed here from
the rules written out in Python; CRCs from pipeline.synth.encode (the synth's encoder), the
ingest side's CRC against the published CRC-8/SAE-J1850 check values, additive checksums computed by hand.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import cast

import can
import cantools
import numpy as np
import pytest
import yaml

from pipeline.decode.checksums import CHECKSUMS, additive_id_len
from pipeline.decode.messages import decode_frames
from pipeline.decode.plan import compile_plan, load_dbc
from pipeline.decode.screening import REASONS, BusConflict, screen_frames
from pipeline.profile.dbc import check_against_dbc
from pipeline.profile.load import profile_from_dict
from pipeline.readers.frames import from_messages
from pipeline.synth.encode import encode
from tests.helpers.drive import DBC, PROFILE

SUV_DBC = Path(__file__).resolve().parents[2] / "pipeline" / "synth" / "suv.dbc"


@pytest.fixture(scope="module")
def db():
    return load_dbc(DBC)


def _profile(**extra):
    raw = yaml.safe_load(PROFILE.read_text())
    raw.update(copy.deepcopy(extra))
    return profile_from_dict(raw, "rules.yaml")


BUSES = {
    "buses": {"pt": [0, "can0"], "radar": [1, "can1"]},
    "default_bus": "pt",
    "messages": {"ESC_Dynamics": {"bus": "radar"}, "SAS_Status": {"transmitted": True}},
}


def _expected_reason(m: can.Message, by_key: dict, prof) -> str | None:
    """The rules of docs/contracts.md, written out frame by frame."""
    msg = by_key.get((m.arbitration_id, m.is_extended_id))
    if msg is None:
        return "unknown_id"
    bus = prof.bus_of(msg.name)
    if bus is not None and not any(type(m.channel) is type(c) and m.channel == c for c in prof.buses[bus]):
        return "other_bus"
    if not m.is_rx and not prof.transmitted_counts(msg.name):
        return "transmitted"
    if len(m.data) < msg.length:
        return "wrong_length"
    return _implausible(msg, bytes(m.data[: msg.length]))


NA_NAMES = ("sna", "not available", "invalid", "error")


def _implausible(msg, data: bytes) -> str | None:
    """The plausibility rule written out with cantools: the first signal (selectors first) whose raw value the
    value table names not available, or whose physical value lies beyond its [minimum|maximum] by over half a step."""
    phys = msg.decode(data, decode_choices=False, scaling=True)
    raw = msg.decode(data, decode_choices=False, scaling=False)
    sigs = {s.name: s for s in msg.signals}
    order = sorted(phys, key=lambda n: (sigs[n].multiplexer_signal is not None, [s.name for s in msg.signals].index(n)))
    for n in order:
        s = sigs[n]
        if any(str(v).lower() in NA_NAMES and int(k) == int(raw[n]) for k, v in (s.choices or {}).items()):
            return "not_available"
        tol = 0.5 * abs(s.scale) + 1e-9 * max(1.0, abs(s.minimum or 0), abs(s.maximum or 0))
        if (s.minimum is not None and phys[n] < s.minimum - tol) or (s.maximum is not None and phys[n] > s.maximum + tol):
            return "out_of_range"
    return None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bus_direction_and_extended_rules_frame_for_frame_against_cantools(db, seed):
    prof = _profile(**BUSES)
    check_against_dbc(prof, db)
    plan = compile_plan(db, None, prof)
    by_key = {(m.frame_id, m.is_extended_frame): m for m in db.messages}
    rng = np.random.default_rng(seed)
    msgs = []
    for i in range(4000):
        m = db.messages[int(rng.integers(len(db.messages)))]
        fid, ext = m.frame_id, m.is_extended_frame
        r = rng.random()
        if r < 0.1:  # the same number with the other ID kind: never this message
            ext = not ext
            fid = fid & 0x7FF if not ext else fid
        n = m.length + (int(rng.integers(-1, 3)) if rng.random() < 0.1 else 0)
        data = bytearray(rng.integers(0, 256, max(n, 0), dtype=np.uint8).tobytes())
        if m.name == "Mux_Diag" and data:
            data[0] %= 2  # cantools refuses pages the DBC does not define
        ch = cast("int | str", [0, 1, "can0", "can1", 2][int(rng.integers(5))])
        msgs.append(
            can.Message(
                timestamp=100.0 + i * 1e-3, arbitration_id=fid, is_extended_id=ext, data=bytes(data), channel=ch, is_rx=bool(rng.random() < 0.8)
            )
        )
    frames = from_messages(msgs)
    scr = screen_frames(frames, plan, backjump=1.0)
    want = [_expected_reason(m, by_key, prof) for m in msgs]
    got = [None if r == 0 else REASONS[r - 1] for r in scr.reason]
    assert got == want
    assert {"unknown_id", "other_bus", "transmitted", "wrong_length"} <= set(want) and want.count(None) > 500
    assert int(scr.long_payload.sum()) == sum(
        1 for m, w in zip(msgs, want) if w is None and len(m.data) > by_key[(m.arbitration_id, m.is_extended_id)].length
    )
    dec = decode_frames(frames, plan, scr.accepted, scr.code)
    checked = 0
    for name, ms in dec.items():
        msg = db.get_message_by_name(name)
        for k, row in enumerate(ms.rows):
            m = msgs[row]
            assert (m.arbitration_id, m.is_extended_id) == (msg.frame_id, msg.is_extended_frame)
            ref = msg.decode(bytes(m.data[: msg.length]), decode_choices=False, scaling=True)
            for sig, v in ms.signals.items():
                if sig in ref:
                    assert v[k] == pytest.approx(float(ref[sig]), rel=1e-12, abs=1e-9, nan_ok=True), (name, sig, row)
                    checked += 1
                else:
                    assert np.isnan(v[k])
    assert checked > 1000


def _m(t, fid, data, **kw):
    return can.Message(timestamp=t, arbitration_id=fid, data=bytes(data), **{"is_extended_id": False, **kw})


def test_exact_reject_counts_per_message_and_reason(db):
    prof = _profile(**BUSES)
    plan = compile_plan(db, None, prof)
    ok8 = bytes(range(1, 9))
    msgs = [
        _m(10.000, 0x100, ok8, channel=0),  # INS_Position, accepted
        _m(10.001, 0x100, ok8, channel=1),  # other_bus
        _m(10.002, 0x100, ok8, channel="can1"),  # other_bus
        _m(10.003, 0x100, ok8, channel=0, is_rx=False),  # transmitted
        _m(10.004, 0x200, ok8, channel=0),  # ESC_Dynamics is on radar: other_bus
        _m(10.005, 0x200, ok8, channel=1, is_rx=False),  # transmitted
        _m(10.006, 0x200, ok8, channel="can1"),  # accepted
        _m(10.007, 0x201, ok8[:4], channel=0, is_rx=False),  # SAS_Status counts tx: accepted
        _m(10.008, 0x201, ok8[:3], channel=0),  # wrong_length
        _m(10.009, 0x201, ok8, channel=0),  # 8 bytes of a 4-byte message: long_payload, accepted
        _m(10.010, 0x201, ok8[:6], channel="can0"),  # long_payload
        _m(10.011, 0x201, ok8, channel=0, is_extended_id=True),  # extended 0x201: unknown
        _m(10.012, 0x7FF, ok8, channel=0),  # unknown
        _m(10.013, 0x7FF, ok8, channel=1),  # unknown
        _m(float("nan"), 0x100, ok8, channel=0),  # bad_timestamp
        _m(float("inf"), 0x100, ok8, channel=0),
        _m(1e308, 0x102, ok8, channel=0),
        _m(-5.0, 0x102, ok8, channel=0),
        _m(10.014, 0x102, ok8, channel=0),  # accepted
        _m(10.014, 0x102, ok8, channel=0),  # duplicate
        _m(10.005, 0x102, ok8, channel=0),  # out_of_order
        can.Message(timestamp=10.02, is_error_frame=True, channel=0),
        _m(10.03, 0x101, b"", is_remote_frame=True, dlc=4, channel=0),
    ]
    scr = screen_frames(from_messages(msgs), plan, backjump=1.0)
    assert scr.by_message(from_messages(msgs), plan) == {
        "INS_Position": {"other_bus": 2, "transmitted": 1, "bad_timestamp": 2},
        "ESC_Dynamics": {"other_bus": 1, "transmitted": 1},
        "SAS_Status": {"wrong_length": 1, "long_payload": 2},
        "0x00000201 (extended)": {"unknown_id": 1},
        "0x7FF": {"unknown_id": 2},
        "INS_Velocity": {"bad_timestamp": 2, "duplicate": 1, "out_of_order": 1},
        "error frames": {"error_frame": 1},
        "INS_Heading": {"remote_frame": 1},
    }
    counts = scr.counts()
    assert counts["bad_timestamp"] == 4 and counts["other_bus"] == 3 and counts["transmitted"] == 2
    assert int(scr.accepted.sum()) + sum(counts.values()) == len(msgs) and int(scr.accepted.sum()) == 6
    assert scr.warnings() == {"long_payload": 2}


def test_message_without_a_bus_on_two_channels_is_an_error(db):
    plan = compile_plan(db, None, _profile())
    one = [_m(1.0, 0x100, bytes(8), channel=0), _m(1.001, 0x100, bytes(8), channel=0), _m(1.002, 0x102, bytes(8), channel=1)]
    screen_frames(from_messages(one), plan, 1.0)  # each message on one channel: fine
    two = [*one, _m(1.003, 0x100, bytes(8), channel=1)]
    with pytest.raises(BusConflict, match=r"message INS_Position is on channels 0, 1: name its bus"):
        screen_frames(from_messages(two), plan, 1.0)
    st = screen_frames(from_messages(one), plan, 1.0).state  # carried across chunks too
    with pytest.raises(BusConflict):
        screen_frames(from_messages([_m(1.004, 0x100, bytes(8), channel="can0")]), plan, 1.0, st)


# ---------------------------------------------------------------------------- checksums and counters (synthetic SUV DBC)


def _sas_frames(n: int, db) -> list[can.Message]:
    msg = db.get_message_by_name("SAS_Status")
    data = encode(msg, {"SteeringWheelAngle": np.linspace(-90, 90, n), "SAS_Counter": np.arange(n) % 16}, n)
    return [
        can.Message(timestamp=50.0 + 0.01 * i, arbitration_id=msg.frame_id, is_extended_id=False, data=bytes(data[i]), channel=0) for i in range(n)
    ]


def _suv_profile(**messages):
    raw = yaml.safe_load((SUV_DBC.parent / "suv_profile.yaml").read_text())
    raw["messages"] = messages
    return profile_from_dict(raw, "suv.yaml")


def test_crc_and_counter_faults_each_cost_exactly_one_frame():
    db = cantools.database.load_file(str(SUV_DBC))
    assert isinstance(db, cantools.database.can.Database)  # a DBC (load_file's type also allows a CDD)
    prof = _suv_profile(SAS_Status={"checksum": {"algorithm": "crc8_sae_j1850", "signal": "SAS_Checksum"}, "counter": {"signal": "SAS_Counter"}})
    check_against_dbc(prof, db)
    plan = compile_plan(db, prof.can_signals(), prof)
    msgs = _sas_frames(80, db)
    assert not screen_frames(from_messages(msgs), plan, 1.0).reason.any()  # the encoder's CRCs and counters pass
    flipped = msgs[10] = _m(msgs[10].timestamp, msgs[10].arbitration_id, bytes([msgs[10].data[0] ^ 0x04]) + bytes(msgs[10].data[1:]), channel=0)
    skipper = msgs[51]
    del msgs[50]  # an ECU missed a cycle: the next frame skips its counter
    tx = _m(msgs[30].timestamp + 0.005, msgs[30].arbitration_id, msgs[3].data, channel=0, is_rx=False)  # another node's frame
    msgs.insert(31, tx)  # tx: rejected, and it never touches the counter
    msgs.insert(61, _m(msgs[60].timestamp, msgs[60].arbitration_id, msgs[60].data, channel=0))  # a duplicate: not a counter skip
    frames = from_messages(msgs)
    whole = screen_frames(frames, plan, 1.0)
    c = whole.counts()
    assert (c["bad_checksum"], c["counter_skip"], c["transmitted"], c["duplicate"]) == (1, 1, 1, 1) and sum(c.values()) == 4
    reason = {id(m): (REASONS[r - 1] if r else None) for m, r in zip(msgs, whole.reason)}
    assert reason[id(flipped)] == "bad_checksum" and reason[id(skipper)] == "counter_skip" and reason[id(tx)] == "transmitted"
    # chunked with the carried state: the same answer
    parts: list[np.ndarray]
    state, parts = None, []
    for a in range(0, len(msgs), 7):
        s = screen_frames(from_messages(msgs[a : a + 7]), plan, 1.0, state)
        state, parts = s.state, [*parts, s.reason]
    assert np.array_equal(np.concatenate(parts), whole.reason)


def test_ingest_crc8_is_sae_j1850_by_its_published_check_values():
    """The ingest side's CRC against the catalogue, not against synth's copy: CRC-8/SAE-J1850 (poly 0x1D,
    init 0xFF, xor-out 0xFF; the variant the code names) has check value 0x4B for ASCII "123456789"
    (Greg Cook's CRC catalogue), and AUTOSAR's CRC library specification (SWS_CRCLibrary, 8-bit SAE J1850)
    lists the results of its test vectors. The checksum's own byte is left out wherever it sits."""
    vectors = {
        b"123456789": 0x4B,
        bytes.fromhex("00000000"): 0x59,
        bytes.fromhex("F20183"): 0x37,
        bytes.fromhex("0FAA0055"): 0x79,
        bytes.fromhex("00FF5511"): 0xB8,
        bytes.fromhex("3322 55AA BBCC DDEE FF"): 0xCB,
        bytes.fromhex("926B55"): 0x8C,
        bytes.fromhex("FFFFFFFF"): 0x74,
    }
    for payload, want in vectors.items():
        body = np.frombuffer(payload, np.uint8)
        for byte in (len(body), 0):  # the checksum byte after the data, then before it
            data = np.insert(body, byte, 0xAA)[None]
            got = CHECKSUMS["crc8_sae_j1850"].fn(data, np.zeros(1, np.uint32), np.zeros(1, bool), byte)
            assert int(got[0]) == want, (payload.hex(), byte)


# Pedal_Status (ID 0x1F0, 8 bytes) with its additive checksum in byte 7, written out by hand:
# (0x01 + 0xF0 (the ID's bytes) + 8 (the length) + payload bytes 0-6) mod 256. This is Toyota's scheme
# (opendbc's toyota_checksum: length + the address's bytes + every byte but the checksum).
PEDAL_BY_HAND = [
    "00 00 00 00 00 00 00 F9",  # 1 + 240 + 8 = 249 = 0xF9
    "E8 03 00 00 00 00 01 E5",  # 249 + 0xE8 (232) + 0x03 + 0x01 = 485; 485 - 256 = 229 = 0xE5
    "2C 01 01 00 00 00 02 29",  # 249 + 0x2C (44) + 0x01 + 0x01 + 0x02 = 297; 297 - 256 = 41 = 0x29
    "E8 03 01 FF FF FF 03 E5",  # 249 + 232 + 3 + 1 + 3 * 255 + 3 = 1253; 1253 - 4 * 256 = 229 = 0xE5 (wraps 4 times)
]


def test_additive_checksum_of_hand_computed_frames():
    byte = 7
    frames = np.array([list(bytes.fromhex(f)) for f in PEDAL_BY_HAND], np.uint8)
    got = additive_id_len(frames, np.full(len(frames), 0x1F0, np.uint32), np.zeros(len(frames), bool), byte)
    assert [int(g) for g in got] == [int(f[byte]) for f in frames]
    # an extended ID sums its four bytes: 0x18FEF100 -> 0x18 + 0xFE + 0xF1 + 0x00 = 24 + 254 + 241 = 519;
    # + 8 + 0x10 (16) = 543; 543 - 512 = 31 = 0x1F
    ext = np.array([[0x10, 0, 0, 0, 0, 0, 0, 0]], np.uint8)
    assert int(additive_id_len(ext, np.array([0x18FEF100], np.uint32), np.array([True]), 7)[0]) == 0x1F


def test_additive_checksum_rule():
    """Screening against the hand-computed frames: each passes; a flipped payload bit, a checksum one off
    and a checksum that leaves out the ID and length (the plain byte sum) are each one bad_checksum."""
    db = cantools.database.load_file(str(SUV_DBC))
    assert isinstance(db, cantools.database.can.Database)  # a DBC (load_file's type also allows a CDD)
    prof = _suv_profile(Pedal_Status={"checksum": {"algorithm": "additive_id_len", "signal": "Pedal_Checksum"}})
    plan = compile_plan(db, prof.can_signals(), prof)
    msg = db.get_message_by_name("Pedal_Status")
    assert (msg.frame_id, msg.length, msg.get_signal_by_name("Pedal_Checksum").start // 8) == (0x1F0, 8, 7)
    good = [bytes.fromhex(f) for f in PEDAL_BY_HAND]
    bad = [
        bytes([good[1][0] ^ 0x01]) + good[1][1:],  # a payload bit flipped: E9 .. E5, the sum would be E6
        good[2][:7] + bytes([0x2A]),  # the checksum one off (0x29 is right)
        good[2][:7] + bytes([0x2C + 0x01 + 0x01 + 0x02]),  # 0x30: the payload's sum alone, no ID or length
    ]
    payloads = [*good, *bad]
    msgs = [can.Message(timestamp=1.0 + 0.02 * i, arbitration_id=0x1F0, is_extended_id=False, data=d) for i, d in enumerate(payloads)]
    scr = screen_frames(from_messages(msgs), plan, 1.0)
    assert [REASONS[r - 1] if r else None for r in scr.reason] == [None] * len(good) + ["bad_checksum"] * len(bad)
