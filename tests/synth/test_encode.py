"""The SUV's DBC and the vectorised encoder against cantools."""

from __future__ import annotations

from pathlib import Path
from typing import cast

import cantools
import numpy as np
import pytest
import yaml

from pipeline.synth import DBC_PATH, PROFILE_PATH
from pipeline.synth.encode import additive_id_len, crc8_j1850, encode

DB = cast(cantools.database.can.Database, cantools.database.load_file(str(DBC_PATH)))  # a DBC (load_file's type also allows a CDD)


def _random_values(msg, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    vals = {}
    for sig in msg.signals:
        if sig.name.endswith("_Checksum"):
            continue
        v = rng.uniform(sig.minimum, sig.maximum, n)
        vals[sig.name] = np.rint(v) if sig.scale == 1 else v
    return vals


def test_dbc_loads_with_signed_and_big_endian_signals() -> None:
    sigs = [s for m in DB.messages for s in m.signals]
    assert any(s.is_signed for s in sigs)
    assert any(s.byte_order == "big_endian" for s in sigs)
    for name in ("SAS_Status", "ESC_Dynamics", "Pedal_Status", "Brake_Status"):
        names = {s.name for s in DB.get_message_by_name(name).signals}
        assert any(n.endswith("_Counter") for n in names) and any(n.endswith("_Checksum") for n in names)


def test_profile_names_only_dbc_signals() -> None:
    profile = yaml.safe_load(PROFILE_PATH.read_text())
    assert profile["longitudinal"] == "pedal" and set(profile["reference"]) == {"lat", "lon"}
    assert set(profile["channels"]) == {"x", "y", "yaw", "vx", "vy", "yaw_rate", "steer", "pedal"}
    for ch in profile["channels"].values():
        for ref in ch["signals"]:
            msg, sig = ref.split(".")
            assert sig in {s.name for s in DB.get_message_by_name(msg).signals}, ref


@pytest.mark.parametrize("msg", DB.messages, ids=lambda m: m.name)
def test_encoder_matches_cantools(msg) -> None:
    rng = np.random.default_rng(msg.frame_id)
    n = 200
    vals = _random_values(msg, rng, n)
    data = encode(msg, vals)
    assert data.shape == (n, msg.length) and data.dtype == np.uint8
    checksum = next((s for s in msg.signals if s.name.endswith("_Checksum")), None)
    for i in range(n):
        v = {k: float(a[i]) for k, a in vals.items()}
        if checksum is not None:
            v[checksum.name] = int(data[i, checksum.start // 8])
        assert msg.encode(v, strict=False) == bytes(data[i]), (msg.name, i)
        dec = msg.decode(bytes(data[i]), decode_choices=False)
        for sig in msg.signals:
            if sig.name in vals:
                assert abs(dec[sig.name] - vals[sig.name][i]) <= 0.5 * sig.scale + 1e-9


def test_crc8_check_value_and_frames_verify() -> None:
    # CRC-8/SAE-J1850 catalogue check value of ASCII "123456789".
    assert int(crc8_j1850(np.frombuffer(b"123456789", dtype=np.uint8)[None, :])[0]) == 0x4B
    msg = DB.get_message_by_name("ESC_Dynamics")
    data = encode(msg, {"YawRate": np.array([1.0, -2.5]), "ESC_Counter": np.array([3, 4])})
    assert list(data[:, 7]) == list(crc8_j1850(data[:, :7]))
    flipped = data.copy()
    flipped[0, 0] ^= 1
    assert crc8_j1850(flipped[:1, :7])[0] != data[0, 7]


def test_values_saturate_at_dbc_range() -> None:
    msg = DB.get_message_by_name("SAS_Status")
    data = encode(msg, {"SteeringWheelAngle": np.array([5000.0, -5000.0])})
    dec = [cast("dict[str, float]", msg.decode(bytes(r)))["SteeringWheelAngle"] for r in data]
    assert dec == [780.0, -780.0]


PRODUCTION_DB = cast(cantools.database.can.Database, cantools.database.load_file(str(Path(DBC_PATH).with_name("suv_production.dbc"))))  # a DBC
ADDITIVE = {"Pedal_Status", "Brake_Status"}


@pytest.mark.parametrize("msg", PRODUCTION_DB.messages, ids=lambda m: m.name)
def test_production_encoder_matches_cantools_and_its_checksums(msg) -> None:
    rng = np.random.default_rng(msg.frame_id + 7)
    n = 100
    vals = _random_values(msg, rng, n)
    data = encode(msg, vals, checksum="additive_id_len" if msg.name in ADDITIVE else "crc8_sae_j1850")
    checksum = next((s for s in msg.signals if s.name.endswith("_Checksum")), None)
    for i in range(n):
        v = {k: float(a[i]) for k, a in vals.items()}
        if checksum is not None:
            v[checksum.name] = int(data[i, 7])
            if msg.name in ADDITIVE:  # opendbc's toyota_checksum: ID bytes + length + bytes 0..6
                want = (msg.frame_id & 0xFF) + (msg.frame_id >> 8) + 8 + int(data[i, :7].sum())
                assert data[i, 7] == want & 0xFF
            else:
                assert data[i, 7] == crc8_j1850(data[i : i + 1, :7])[0]
        assert msg.encode(v, strict=False) == bytes(data[i]), (msg.name, i)


def test_additive_checksum_of_an_extended_id_counts_its_four_bytes() -> None:
    payload = np.array([[1, 2, 3, 4, 5, 6, 7]], dtype=np.uint8)
    assert int(additive_id_len(0x18FEF100, payload)[0]) == (0x18 + 0xFE + 0xF1 + 0x00 + 8 + 28) & 0xFF
    with pytest.raises(ValueError, match="unknown checksum"):
        encode(PRODUCTION_DB.get_message_by_name("Pedal_Status"), {}, 1, checksum="xor")
