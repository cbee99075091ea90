"""The fast readers against python-can, frame for frame: real files from python-can's writers, hand-built BLF objects
python-can reads but does not write, parse-block boundaries everywhere, truncated and corrupt files, random bytes.

The oracle is python-can's reader on the same file (`fast=False`: python-can's LogReader classes behind the same
wrapper, which test_can_log checks against can.LogReader itself): same frames, same skipped-line count, or the same
one-line error.
"""

from __future__ import annotations

import gzip
import struct

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.errors import LogFormatError
from pipeline.readers import ReadStats, concat, iter_can_log, read_can_log
from pipeline.readers.fast import blf, candump
from pipeline.readers.frames import frame_differences
from tests.helpers.reader_fixtures import (
    T0,
    blf_file,
    blf_object,
    can_error_ext,
    can_fd_message,
    can_fd_message_64,
    can_message,
    log_reader_batch,
    mixed_messages,
    write,
)


def outcome(path, **kw):
    """(frames, stats) or the error message."""
    try:
        return read_can_log(path, **kw)
    except LogFormatError as exc:
        return str(exc)


def chunked_outcome(path, chunk_frames, **kw):
    """(the chunks joined, stats) or the error message, reading in chunks of chunk_frames."""
    stats = ReadStats()
    try:
        chunks = list(iter_can_log(path, chunk_frames=chunk_frames, stats=stats, **kw))
    except LogFormatError as exc:
        return str(exc)
    assert all(len(c) == chunk_frames for c in chunks[:-1]) and all(0 < len(c) <= chunk_frames for c in chunks)
    return (concat(chunks) if chunks else read_can_log(path, **kw)[0]), stats


def assert_same_as_python_can(path, expect_fast=True, chunk_frames=7, **kw):
    """The fast reader's outcome == python-can's behind the same wrapper (frames, counts, or the one-line error)
    == can.LogReader's own frames where it reads the file == the fast reader's chunked read joined."""
    got, want = outcome(path, fast=True, **kw), outcome(path, fast=False, **kw)
    chunked = chunked_outcome(path, chunk_frames, **kw)
    if isinstance(want, str) or isinstance(got, str):
        assert got == want
        assert chunked == got  # the same error, raised while reading chunks
        return got
    assert frame_differences(got[0], want[0]) == [], frame_differences(got[0], want[0])
    assert got[1].lines_skipped == want[1].lines_skipped
    assert got[1].time_base == want[1].time_base
    assert got[1].frames == want[1].frames == len(got[0]) and got[1].bad_timestamps == want[1].bad_timestamps
    if not kw:  # can.LogReader itself (no allow_truncated / time zone of ours)
        try:
            direct = log_reader_batch(path)
        except UnicodeDecodeError:  # ours reads text logs with errors="replace" (test_candump_invalid_utf8)
            direct = None
        assert direct is None or frame_differences(got[0], direct) == []
    assert frame_differences(chunked[0], got[0]) == []
    assert chunked[1].to_dict() == got[1].to_dict()
    if expect_fast:
        assert got[1].reader == "fast" and got[1].fallback is None, got[1]
    return got


@pytest.fixture
def small_blocks(monkeypatch):
    """Parse blocks of a few hundred bytes, so every frame sits near a block boundary somewhere."""
    monkeypatch.setattr(candump, "TEXT_BLOCK", 97)
    monkeypatch.setattr(blf, "BLF_BLOCK", 301)


# --------------------------------------------------------------------------- files python-can writes


@pytest.mark.parametrize("fmt", ["blf", "log"])
@pytest.mark.parametrize("seed", [0, 1])
def test_python_can_files(tmp_path, fmt, seed):
    msgs = mixed_messages(1500, seed=seed, channels=(0, 1, 2))
    path = write(msgs, tmp_path / f"m.{fmt}")
    frames, stats = assert_same_as_python_can(path)
    assert frame_differences(frames, log_reader_batch(path)) == []
    assert stats.lines_by_python_can == 0
    assert frames.is_fd.any() and frames.is_error.any() and frames.is_remote.any() and (~frames.is_rx).any() and frames.is_extended.any()


@pytest.mark.parametrize("fmt", ["blf", "log"])
def test_block_boundaries(tmp_path, fmt, small_blocks):
    path = write(mixed_messages(400, seed=3), tmp_path / f"m.{fmt}")
    assert_same_as_python_can(path)


@pytest.mark.parametrize("container", [40, 100, 1000])
@pytest.mark.parametrize("level", [0, 6])
def test_blf_container_sizes_and_no_compression(tmp_path, container, level):
    # objects straddle containers; level 0 writes uncompressed containers
    path = write(mixed_messages(300, seed=4), tmp_path / "m.blf", max_container_size=container, compression_level=level)
    assert_same_as_python_can(path)


def test_blf_relative_and_boot_clock_starts(tmp_path):
    for t0 in (0.0, 5000.123456):
        path = write(mixed_messages(200, seed=5, t0=t0), tmp_path / f"r{t0}.blf")
        frames, stats = assert_same_as_python_can(path)
        assert stats.time_base == "relative"


def test_gzipped_logs_go_to_python_can_and_say_so(tmp_path):
    path = write(mixed_messages(100, seed=6), tmp_path / "m.log")
    gz = tmp_path / "m.log.gz"
    gz.write_bytes(gzip.compress(path.read_bytes()))
    frames, stats = read_can_log(gz)
    assert stats.fallback is not None
    assert stats.reader == "python-can" and "gzip" in stats.fallback
    assert frame_differences(frames, read_can_log(path)[0]) == []


# --------------------------------------------------------------------------- BLF objects python-can reads but does not write


def _crafted_objects(rng):
    objs = []
    for k in range(400):
        kind = k % 9
        ch = int(rng.integers(1, 4))
        arb = int(rng.integers(0, 0x800))
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
        ticks = 1000 * k + int(rng.integers(0, 999))
        version = 2 if k % 2 else 1
        if kind == 0:
            body = can_message(ch, arb, data.ljust(8, b"\0"), dlc=len(data), tx=bool(k % 3 == 0))
            objs.append(blf_object(86, body, ticks, version))  # CAN_MESSAGE2
        elif kind == 1:
            body = can_message(ch, arb, b"\0" * 8, dlc=int(rng.integers(0, 16)), remote=True, ext=True)
            objs.append(blf_object(1, body, ticks, version))
        elif kind == 2:
            body = can_message(ch, arb, bytes(8), dlc=15)  # DLC above 8 on classic CAN: python-can keeps the 8 bytes
            objs.append(blf_object(1, body, ticks, version, ten_us=True))
        elif kind == 3:
            n = int(rng.choice([12, 20, 48, 64]))
            payload = bytes(rng.integers(0, 256, n, dtype=np.uint8))
            objs.append(
                blf_object(
                    100, can_fd_message(ch, arb, payload.ljust(64, b"\0"), dlc=int(rng.integers(9, 16)), brs=True, esi=k % 4 == 0), ticks, version
                )
            )
        elif kind == 4:
            n = int(rng.choice([0, 8, 24, 64]))
            payload = bytes(rng.integers(0, 256, n, dtype=np.uint8))
            objs.append(
                blf_object(
                    101, can_fd_message_64(ch, arb, payload, dlc=int(rng.integers(0, 16)), brs=True, tx=k % 5 == 0, ext=k % 3 == 0), ticks, version
                )
            )
        elif kind == 5:  # python-can issue 1905: valid_bytes above the data the object holds -> zero padding
            objs.append(blf_object(101, can_fd_message_64(ch, arb, b"\x11" * 8, dlc=15, valid=64), ticks, version))
        elif kind == 6:
            objs.append(blf_object(101, can_fd_message_64(ch, arb, b"", dlc=4, remote=True, fd=False), ticks, version))
        elif kind == 7:
            objs.append(blf_object(73, can_error_ext(ch, arb | 0x80000000, data.ljust(8, b"\0"), len(data)), ticks, version))
        else:  # objects that are not CAN frames: LIN message, CAN statistic, global marker, an unknown type
            objs.append(blf_object(int(rng.choice([11, 4, 96, 999])), bytes(rng.integers(0, 256, 20, dtype=np.uint8)), ticks, version))
    return objs


@pytest.mark.parametrize("container", [64, 4096, 128 * 1024])
def test_blf_every_can_object_type(tmp_path, container):
    rng = np.random.default_rng(7)
    path = blf_file(tmp_path / "c.blf", _crafted_objects(rng), container=container)
    frames, stats = assert_same_as_python_can(path)
    assert stats.skipped_objects and sum(stats.skipped_objects.values()) == 400 // 9 + (1 if 400 % 9 > 8 else 0)
    assert frames.data.shape[1] == 64 and frames.is_fd.any() and frames.is_error.any()


def test_blf_crafted_with_small_blocks(tmp_path, small_blocks):
    path = blf_file(tmp_path / "c.blf", _crafted_objects(np.random.default_rng(8)), container=500)
    assert_same_as_python_can(path)


def test_blf_huge_tick_counts_use_exact_decimal(tmp_path):
    objs = [
        blf_object(1, can_message(1, 0x100, b"\1" * 8), ticks, ten_us=ten)
        for ticks, ten in [(2**53 + 1, False), (2**63 + 12345, False), (2**60 + 7, True), (3, True)]
    ]
    frames, _ = assert_same_as_python_can(blf_file(tmp_path / "h.blf", objs))
    assert len(frames) == 4


def top_level_objects(path):
    """(offset, header size, type) of a BLF's top-level objects, walked from the file header's size (the test's
    own walk, as the format lays them out: size, then size % 4 bytes of padding)."""
    data = path.read_bytes()
    (at,) = struct.unpack_from("<I", data, 4)
    out = []
    while at + 16 <= len(data):
        _, hdr, _, size, kind = struct.unpack_from("<4sHHLL", data, at)
        out.append((at, hdr, kind))
        at += size + size % 4
    return out


def test_blf_uncompressed_and_unknown_compression_containers(tmp_path):
    objs = [blf_object(1, can_message(1, i, b"\2" * 8), 10 * i) for i in range(50)]
    assert_same_as_python_can(blf_file(tmp_path / "u.blf", objs, method=0, container=200))
    path = blf_file(tmp_path / "x.blf", objs, method=7, container=200)
    # python-can skips every container (no frame, exit 0); BLF defines methods 0 and 2 only: the frames cannot be read
    assert len(log_reader_batch(path)) == 0
    msg = assert_same_as_python_can(path)
    first = top_level_objects(path)[0][0]
    assert (
        msg
        == f"{path}: corrupt BLF: damaged log container at byte {first}: compression method 7 (BLF defines 0, none, and 2, zlib): its frames cannot be read"
    )


def test_blf_top_level_objects_that_are_not_containers_are_counted(tmp_path):
    objs = [blf_object(1, can_message(1, i, b"\3" * 8), 10 * i) for i in range(20)]
    frames, stats = assert_same_as_python_can(blf_file(tmp_path / "t.blf", objs, extra_top=blf_object(96, b"\0" * 24)))
    assert len(frames) == 20 and stats.skipped_objects == {"top-level GLOBAL_MARKER": 1}


@pytest.mark.parametrize("kind, version", [(96, 2), (999, 1), (11, 1)])
def test_blf_foreign_top_level_objects_between_containers_are_skipped(tmp_path, kind, version):
    """A foreign object (its own 32/40-byte header) after any container, the last one included: skipped and counted;
    the frames are python-can's LogReader's (the oracle), every one of them. Type 11 (LIN_MESSAGE) is what a flipped
    bit makes of a container's 10: with its own header it is a legitimate object, not a damaged container."""
    objs = [blf_object(1, can_message(1, i, b"\6" * 8), 10 * i) for i in range(60)]
    path = blf_file(tmp_path / "f.blf", objs, container=400, extra_top=blf_object(kind, b"\1" * 20, 7, version))
    frames, stats = assert_same_as_python_can(path)
    assert len(frames) == len(log_reader_batch(path)) == 60
    assert sum(stats.skipped_objects.values()) == 1 and top_level_objects(path)[-1][1:] == (32 if version == 1 else 40, kind)


@pytest.mark.parametrize("gz", [False, True])
@pytest.mark.parametrize("field, bit", [("type", 0), ("type", 3), ("method", 0), ("method", 2)])
def test_blf_a_damaged_last_container_is_an_error(tmp_path, field, bit, gz):
    """The last container's type or compression with one bit flipped: python-can skips it (its frames lost, exit 0);
    both readers raise the one line naming the file and the container's byte offset."""
    objs = [blf_object(1, can_message(1, i, b"\7" * 8), 10 * i) for i in range(60)]
    path = blf_file(tmp_path / "d.blf", objs, container=400)
    tops = top_level_objects(path)
    assert len(tops) > 3 and all(t[1:] == (16, 10) for t in tops)  # python-can's writer's layout: containers only
    last = tops[-1][0]
    data = bytearray(path.read_bytes())
    data[last + (12 if field == "type" else 16)] ^= 1 << bit
    path.write_bytes(bytes(data))
    lost = len(objs) - len(log_reader_batch(path))
    assert lost > 0  # the oracle: python-can drops the last container's frames without a word
    value = (10 if field == "type" else 2) ^ (1 << bit)
    if gz:
        gz_path = tmp_path / "d.blf.gz"
        gz_path.write_bytes(gzip.compress(bytes(data)))
        path = gz_path
    msg = assert_same_as_python_can(path, expect_fast=False) if gz else assert_same_as_python_can(path)
    want = f"object type {value} with a container's 16-byte header" if field == "type" else f"compression method {value} (BLF defines"
    assert isinstance(msg, str) and msg.startswith(f"{path}: corrupt BLF: damaged log container at byte {last}: ") and want in msg, msg


def test_blf_unknown_header_version_is_handed_to_python_can(tmp_path):
    good = [blf_object(1, can_message(1, i, b"\4" * 8), 10 * i) for i in range(30)]
    odd = bytearray(blf_object(1, can_message(1, 0x7FF, b"\5" * 8), 400))
    odd[6:8] = struct.pack("<H", 3)
    path = blf_file(tmp_path / "v.blf", good[:10] + [bytes(odd)] + good[10:], container=300)
    got = assert_same_as_python_can(path, expect_fast=False)
    assert got[1].fallback and "header version 3" in got[1].fallback and len(got[0]) == 30


def test_blf_not_a_blf(tmp_path):
    (tmp_path / "n.blf").write_bytes(b"hello, this is not a BLF file at all" * 5)
    msg = assert_same_as_python_can(tmp_path / "n.blf", expect_fast=False)
    assert isinstance(msg, str) and "BLFParseError" in msg
    (tmp_path / "e.blf").write_bytes(b"")
    assert isinstance(assert_same_as_python_can(tmp_path / "e.blf", expect_fast=False), str)


# --------------------------------------------------------------------------- truncated and corrupt BLF


@pytest.fixture(scope="module")
def blf_bytes(tmp_path_factory):
    path = write(mixed_messages(600, seed=9), tmp_path_factory.mktemp("t") / "m.blf", max_container_size=2000)
    return path.read_bytes()


def test_truncated_blf_same_error_or_same_frames(tmp_path, blf_bytes):
    rng = np.random.default_rng(10)
    cuts = sorted({int(c) for c in rng.integers(1, len(blf_bytes), 25)} | {143, 144, 150, 160, 170, len(blf_bytes) - 1})
    for cut in cuts:
        path = tmp_path / f"cut{cut}.blf"
        path.write_bytes(blf_bytes[:cut])
        msg = assert_same_as_python_can(path, expect_fast=False)
        assert isinstance(msg, str) and ("truncated BLF" in msg or "unpack" in msg or "BLF" in msg), msg
        got = assert_same_as_python_can(path, expect_fast=False, allow_truncated=True)
        if not isinstance(got, str):
            assert got[1].truncated


def test_corrupt_blf_same_error_or_same_frames(tmp_path, blf_bytes):
    rng = np.random.default_rng(11)
    body = bytearray(blf_bytes)
    # uncompressed containers, so that corruption hits the objects themselves
    plain = write(mixed_messages(300, seed=12), tmp_path / "p.blf", max_container_size=3000, compression_level=0).read_bytes()
    for k in range(40):
        src = bytearray(plain if k % 2 else body)
        for _ in range(int(rng.integers(1, 4))):
            src[int(rng.integers(144, len(src)))] = int(rng.integers(0, 256))
        path = tmp_path / f"bad{k}.blf"
        path.write_bytes(bytes(src))
        fast_out = outcome(path, fast=True)
        if isinstance(fast_out, str) and "size 0" in fast_out:
            continue  # python-can would loop forever on an object of size 0
        want = outcome(path, fast=False)
        if isinstance(want, str) or isinstance(fast_out, str):
            assert fast_out == want
        else:
            assert frame_differences(fast_out[0], want[0]) == []


def test_blf_object_of_size_zero_is_an_error_not_a_hang(tmp_path):
    objs = [blf_object(1, can_message(1, i, b"\4" * 8), 10 * i) for i in range(5)]
    bad = bytearray(objs[2])
    bad[8:12] = b"\0\0\0\0"
    path = blf_file(tmp_path / "z.blf", objs[:2] + [bytes(bad)] + objs[3:])
    with pytest.raises(LogFormatError, match="size 0"):
        read_can_log(path)


# --------------------------------------------------------------------------- candump text


CANDUMP_LINES = [
    "(1700000000.000100) can0 123#DEADBEEF",
    "(1700000000.000200) can0 123#DEADBEEF R",
    "(1700000000.000300) vcan1 12345678#0011223344556677 T",
    "(1700000000.000400) can0 0123#11",  # 4 hex digits: extended, python-can's rule
    "(1700000000.000500) can0 7FF#R",
    "(1700000000.000600) can0 7FF#R8 T",
    "(1700000000.000700) can0 7FF#r03",
    "(1700000000.000800) can0 20000080#",  # error frame
    "(1700000000.000900) can0 20000080#0000000000000000 R",
    "(1700000000.001000) can1 123##1" + "AB" * 64,
    "(1700000000.001100) can1 123##3" + "CD" * 12 + " T",
    "(1700000000.001200) can1 123##0",
    "(1700000000.001300) can1 123##2R",
    "(1700000000.001400) 7 456#",  # an all-digit interface: python-can makes it an int
    "(1700000000.123456789) can0 456#01",  # nanoseconds: too many digits for the integer path
    "(1.5) can0 1#01",
    "(0.) can0 1#01",
    "(12) can0 1#01",
    "(nan) can0 1#01",
    "(inf) can0 1#01",
    "(1e308) can0 1#01",
    "(-5.0) can0 1#01",
    "",
    "   ",
    "\t(1700000000.000100)   can0\t123#00  ",
    "(1700000000.000100) can0 123#0",  # odd hex digit count: python-can makes the last nibble a byte
    "(1700000000.000100) can0 123#" + "11" * 70,  # more than 64 bytes
    "(1700000000.000100) can0 123#00 R ",
    "(1700000000.000100) kanäl0 123#00",
    "(1700000000.000100) can0 1234567890#00",  # more than 8 hex digits
    "(1700000000.000100) can0 0x12#00",
]


def test_candump_line_forms(tmp_path):
    path = tmp_path / "forms.log"
    path.write_text("\n".join(CANDUMP_LINES) + "\n", encoding="utf-8")
    frames, stats = assert_same_as_python_can(path)
    assert len(frames) == len([x for x in CANDUMP_LINES if x.strip()])
    assert stats.lines_by_python_can > 0 and stats.lines_skipped == 2
    assert set(frames.channels) >= {"can0", "vcan1", 7, None}
    assert np.isnan(frames.timestamp).sum() == 1 and np.isinf(frames.timestamp).sum() == 1 and stats.bad_timestamps >= 3


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
@pytest.mark.parametrize("final_newline", [True, False])
def test_candump_newlines(tmp_path, newline, final_newline):
    path = tmp_path / "nl.log"
    text = newline.join(CANDUMP_LINES[:14] + ["", CANDUMP_LINES[0]]) + (newline if final_newline else "")
    path.write_bytes(text.encode())
    assert_same_as_python_can(path)


def test_candump_block_boundaries_with_every_form(tmp_path, small_blocks):
    path = tmp_path / "b.log"
    path.write_bytes(("\r\n".join(CANDUMP_LINES * 3)).encode())
    assert_same_as_python_can(path)


@pytest.mark.parametrize(
    "bad",
    [
        "garbage",
        "(1.0) can0",
        "(1.0) can0 123",
        "(x) can0 123#00",
        "(1.0) can0 12G#00",
        "(1.0) can0 123#0G",
        "# a comment",
        "(1.0) can0 123##",
        "(1.0) can0 123#00 X",
        "(1.0) can0 123#00 \tr",
    ],
)
def test_candump_errors_name_the_same_line(tmp_path, bad):
    path = tmp_path / "e.log"
    path.write_text("\n".join([*CANDUMP_LINES[:5], bad, *CANDUMP_LINES[:3]]) + "\n")
    msg = assert_same_as_python_can(path)
    assert isinstance(msg, str) and msg.split(": ", 1)[1].startswith("line 6: "), msg


def test_candump_invalid_utf8(tmp_path):
    path = tmp_path / "u.log"
    path.write_bytes(b"(1.0) can0 123#00\n(2.0) can\xff0 123#00\n(3.0) can0 123#01\n")
    frames, _ = assert_same_as_python_can(path)
    assert "can\ufffd0" in frames.channels


def test_candump_many_interfaces(tmp_path):
    lines = [f"({1.0 + i / 1000:.6f}) if{i % 40} {i % 0x800:03X}#00" for i in range(2000)]
    lines += [f"({3.0 + i / 1000:.6f}) interface_name_{i % 3} 123#01" for i in range(50)]
    path = tmp_path / "i.log"
    path.write_text("\n".join(lines) + "\n")
    frames, _ = assert_same_as_python_can(path)
    assert len(frames.channels) == 43


_LINE_PARTS = st.sampled_from(
    [
        "(",
        ")",
        "1700000000",
        ".",
        "000123",
        " ",
        "  ",
        "\t",
        "can0",
        "#",
        "##",
        "1",
        "7FF",
        "12345678",
        "DEADBEEF",
        "R",
        "T",
        "r",
        "\n",
        "\r",
        "é",
        "\x00",
        "x",
    ]
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(parts=st.lists(_LINE_PARTS, max_size=60), noise=st.binary(max_size=40))
def test_candump_random_text_never_a_traceback(tmp_path, parts, noise):
    path = tmp_path / "r.log"
    path.write_bytes("".join(parts).encode() + noise)
    assert_same_as_python_can(path, expect_fast=False)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.binary(max_size=300))
def test_candump_random_bytes_never_a_traceback(tmp_path, data):
    path = tmp_path / "b.log"
    path.write_bytes(data)
    assert_same_as_python_can(path, expect_fast=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), flips=st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), min_size=1, max_size=4))
def test_candump_mutated_valid_log(tmp_path, seed, flips):
    msgs = mixed_messages(60, seed=seed % 1000)
    text = bytearray(write(msgs, tmp_path / "v.log").read_bytes())
    for pos, val in flips:
        text[pos % len(text)] = val
    path = tmp_path / "mut.log"
    path.write_bytes(bytes(text))
    assert_same_as_python_can(path, expect_fast=False)


def test_truncated_candump_same_error_or_same_frames(tmp_path):
    """A log cut anywhere (a copy stopped mid-write): the same frames, or the same one-line error, as python-can."""
    text = write(mixed_messages(400, seed=15, channels=(0, 1, 2)), tmp_path / "whole.log").read_bytes()
    rng = np.random.default_rng(16)
    cuts = sorted({int(c) for c in rng.integers(1, len(text), 40)} | {1, 2, 20, len(text) - 2, len(text) - 1})
    outcomes = {"frames": 0, "error": 0}
    for cut in cuts:
        path = tmp_path / f"cut{cut}.log"
        path.write_bytes(text[:cut])
        got = assert_same_as_python_can(path, expect_fast=False)
        outcomes["error" if isinstance(got, str) else "frames"] += 1
        if not isinstance(got, str):
            assert len(got[0]) <= text[:cut].count(b"\n") + 1
    assert outcomes["frames"] and outcomes["error"]  # both kinds of cut were seen


def test_candump_large_log_chunks(tmp_path):
    path = write(mixed_messages(3000, seed=13), tmp_path / "big.log")
    from pipeline.readers import concat, iter_can_log

    chunks = list(iter_can_log(path, chunk_frames=500))
    assert [len(c) for c in chunks] == [500] * 6
    assert frame_differences(concat(chunks), log_reader_batch(path)) == []


def test_log_reader_messages_equal(tmp_path):
    """Spot check straight against can.Message objects (not through from_messages)."""
    path = write(mixed_messages(200, seed=14), tmp_path / "s.blf")
    frames, _ = read_can_log(path)
    with can.LogReader(str(path)) as r:
        for i, m in enumerate(r):
            assert frames.timestamp[i] == m.timestamp and frames.arbitration_id[i] == m.arbitration_id
            assert frames.channel_values()[i] == m.channel and bool(frames.is_rx[i]) == m.is_rx and bool(frames.is_fd[i]) == m.is_fd
            assert frames.length[i] == (m.dlc if m.is_remote_frame else len(m.data)) and frames.dlc[i] == m.dlc
            if not m.is_remote_frame:
                assert frames.data[i, : frames.length[i]].tobytes() == bytes(m.data)
    assert T0 < frames.timestamp[0] < T0 + 1


def test_blf_header_struct_and_start_time_are_python_cans():
    """The fast reader restates python-can's BLF file header and SYSTEMTIME conversion (so as not to import python-can)."""
    from can.io import blf as pc_blf

    assert blf.FILE_HEADER_STRUCT.format == pc_blf.FILE_HEADER_STRUCT.format
    for st_ in [
        (2024, 3, 0, 9, 10, 47, 21, 123),
        (1970, 1, 4, 1, 0, 0, 0, 0),
        (2024, 2, 4, 30, 0, 0, 0, 0),
        (0, 0, 0, 0, 0, 0, 0, 0),
        (2024, 1, 1, 1, 0, 0, 0, 1000),
    ]:
        assert blf.systemtime_to_timestamp(st_) == pc_blf.systemtime_to_timestamp(st_), st_
