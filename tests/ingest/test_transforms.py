"""The transform and checksum registries against direct computations (oracles: numpy, the synth encoder, a hand CRC)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.decode.checksums import CHECKSUMS, additive_id_len, counter_skips, crc8_sae_j1850
from pipeline.profile.transforms import TRANSFORMS, TransformContext, apply, check_params, unwrap
from pipeline.synth.encode import crc8_j1850

CTX = TransformContext()


def test_every_transform_is_documented_with_units():
    for name, t in TRANSFORMS.items():
        assert t.doc and ("[" in t.doc or "unit" in t.doc or "(" in t.doc), name


def test_multi_input_transforms():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=(3, 50))
    assert np.array_equal(apply("sum", [a, b], {}, CTX), a + b)
    assert np.allclose(apply("mean", [a, b, c], {}, CTX, scale=2.0, offset=1.0), 2.0 * (a + b + c) / 3 + 1.0)
    w = check_params("weighted", {"weights": [1.0, -0.5]}, 2)
    assert np.allclose(apply("weighted", [a, b], w, CTX), a - 0.5 * b)
    with pytest.raises(ValueError, match="list of 3 numbers"):
        check_params("weighted", {"weights": [1.0, -0.5]}, 3)


def test_overflowing_scale_gives_inf_not_an_exception():
    v = apply("linear", [np.array([1e308, 1.0])], {}, CTX, scale=1e10)
    assert np.isinf(v[0]) and v[1] == 1e10


@pytest.mark.parametrize("deg", [False, True])
def test_unwrap_equals_the_true_angle_and_chunks_equal_whole(deg):
    true = np.cumsum(np.full(2000, 0.05))  # 100 rad: about 16 turns
    wrapped = (true + np.pi) % (2 * np.pi) - np.pi
    x = np.rad2deg(wrapped) if deg else wrapped
    name = "unwrap_deg" if deg else "unwrap_rad"
    t = TRANSFORMS[name]
    assert t.period is not None
    rad = apply(name, [x], {}, CTX)
    whole, _, wraps = unwrap(rad, t.period)
    assert np.allclose(whole, true, atol=1e-9) and wraps == int((true[-1] + np.pi) // (2 * np.pi)) == 16
    st, parts = None, []
    for chunk in np.array_split(rad, [1, 7, 300, 301, 1500]):
        out, st, _ = unwrap(chunk, t.period, st)
        parts.append(out)
    assert np.array_equal(np.concatenate(parts), whole)  # bit for bit
    nan = rad.copy()
    nan[[5, 500]] = np.nan
    out, _, _ = unwrap(nan, t.period)
    assert np.isnan(out[[5, 500]]).all() and np.allclose(np.delete(out, [5, 500]), np.delete(whole, [5, 500]))


def _crc_bitwise(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_crc8_j1850_matches_a_bitwise_crc_and_the_synth_encoder():
    rng = np.random.default_rng(1)
    data = rng.integers(0, 256, size=(200, 8), dtype=np.uint8)
    got = crc8_sae_j1850(data, np.zeros(200, np.uint32), np.zeros(200, bool), 7)
    assert np.array_equal(got, crc8_j1850(data[:, :7]))
    assert [int(g) for g in got[:20]] == [_crc_bitwise(bytes(r[:7])) for r in data[:20]]
    assert _crc_bitwise(b"123456789") == 0x4B  # the CRC-8/SAE-J1850 check value
    assert set(CHECKSUMS) >= {"crc8_sae_j1850", "additive_id_len"}


def test_additive_checksum():
    data = np.array([[1, 2, 3, 0], [255, 255, 255, 0]], np.uint8)
    fid = np.array([0x2E4, 0x18FEF100], np.uint32)
    ext = np.array([False, True])
    got = additive_id_len(data, fid, ext, 3)
    assert int(got[0]) == (0x02 + 0xE4 + 4 + 1 + 2 + 3) % 256
    assert int(got[1]) == (0x18 + 0xFE + 0xF1 + 0x00 + 4 + 3 * 255) % 256


def test_counter_continuity_carried_across_chunks():
    c = np.array([3, 4, 5, 7, 8, 8, 9, 0, 1], np.int64)  # 5 -> 7 lost one, 8 -> 8 repeated, 9 -> 0 lost six (4 bits: 9 -> 10)
    skip, last = counter_skips(c, 4, None)
    assert skip.tolist() == [False, False, False, True, False, True, False, True, False] and last == 1
    c4 = np.array([14, 15, 0, 1], np.int64)
    assert not counter_skips(c4, 4, 13)[0].any()
    a, la = counter_skips(c[:4], 4, None)
    b, _ = counter_skips(c[4:], 4, la)
    assert np.concatenate([a, b]).tolist() == skip.tolist()


def test_geodetic_east_and_north_of_one_context_are_pyprojs_for_each_batch():
    """x and y of one batch share one projection; a context asked about other positions projects those (oracle:
    pyproj's transverse Mercator at the reference, called directly)."""
    from pyproj import Proj

    lat0, lon0 = 48.1, 11.5
    proj = Proj(proj="tmerc", lat_0=lat0, lon_0=lon0, k_0=1.0, x_0=0.0, y_0=0.0, ellps="WGS84", units="m")
    ctx = TransformContext((lat0, lon0))
    rng = np.random.default_rng(3)
    for _ in range(3):
        lat, lon = lat0 + rng.uniform(-0.01, 0.01, 50), lon0 + rng.uniform(-0.01, 0.01, 50)
        east, north = proj(lon, lat)
        assert np.array_equal(apply("geodetic_east", [lat.copy(), lon.copy()], {}, ctx), east)
        assert np.array_equal(apply("geodetic_north", [lat.copy(), lon.copy()], {}, ctx), north)
    lat[0] += 1e-9  # one bit of difference is another position
    assert apply("geodetic_north", [lat, lon], {}, ctx)[0] == proj(lon[:1], lat[:1])[1][0]
