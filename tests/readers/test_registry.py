"""The one reader registry against python-can's own (`can.io.player.MESSAGE_READERS`, plugins included): every suffix
python-can reads is registered with python-can's reader class, each fast reader for its suffix, and the factory reads
through the registry (a reader put into it is the one used)."""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil

import pytest
from can.io.player import MESSAGE_READERS

from pipeline.errors import LogFormatError
from pipeline.readers import READERS, ReadStats, concat, find_logs, iter_can_log, kind_of, read_csv_log
from pipeline.readers import fast as fast_package
from pipeline.readers.fast.blf import blf_chunks
from pipeline.readers.fast.candump import candump_chunks
from pipeline.readers.frames import frame_differences
from tests.helpers.reader_fixtures import mixed_messages, write

FAST = {".log": candump_chunks, ".blf": blf_chunks}  # the fast readers and the suffixes they read


def test_every_suffix_python_can_reads_is_registered_with_python_cans_reader():
    assert MESSAGE_READERS, "python-can's registry is empty: nothing to check against"
    for suffix, cls in MESSAGE_READERS.items():
        assert suffix in READERS, suffix
        assert READERS[suffix].python_can is cls, suffix
    # whatever python-can does not read is a table format, read by its own reader
    for suffix, reader in READERS.items():
        if suffix not in MESSAGE_READERS:
            assert reader.kind == "table" and reader.python_can is None and reader.table is not None, suffix


def test_kinds():
    assert {s for s, r in READERS.items() if r.kind == "table"} == {".csv"}
    assert READERS[".csv"].table is read_csv_log
    assert all(r.kind == "can" and r.table is None for s, r in READERS.items() if s != ".csv")


def test_each_fast_reader_is_registered_for_its_suffixes():
    assert {s: r.fast for s, r in READERS.items() if r.fast is not None} == FAST
    # every reader the fast package defines is in the registry (a new one left unregistered would never run)
    defined = set()
    for info in pkgutil.iter_modules(fast_package.__path__):
        module = importlib.import_module(f"{fast_package.__name__}.{info.name}")
        defined |= {f for name, f in vars(module).items() if name.endswith("_chunks") and callable(f) and f.__module__ == module.__name__}
    assert defined == set(FAST.values())


@pytest.mark.parametrize("suffix", sorted(FAST))
def test_the_factory_uses_the_registered_fast_reader(tmp_path, monkeypatch, suffix):
    """Oracle: a stand-in fast reader registered for the suffix gives the frames, python-can's give them without it."""
    path = write(mixed_messages(50, seed=3), tmp_path / f"m{suffix}")
    want = concat(list(iter_can_log(path, fast=False)))
    calls = []

    def stand_in(path, chunk_frames, stats, *, allow_truncated, time_zone):
        calls.append(path)
        yield want.take(slice(0, 10))

    monkeypatch.setitem(READERS, suffix, dataclasses.replace(READERS[suffix], fast=stand_in))
    stats = ReadStats()
    got = concat(list(iter_can_log(path, stats=stats)))
    assert calls == [path] and stats.reader == "fast" and frame_differences(got, want.take(slice(0, 10))) == []
    monkeypatch.setitem(READERS, suffix, dataclasses.replace(READERS[suffix], fast=None))
    stats = ReadStats()
    assert frame_differences(concat(list(iter_can_log(path, stats=stats))), want) == [] and stats.reader == "python-can"


def test_kind_of_and_find_logs_follow_the_registry(tmp_path):
    for suffix in READERS:
        (tmp_path / f"a{suffix}").write_text("time,x\n0,1\n")
    (tmp_path / "b.txt").write_text("not a log")
    assert [p.name for p in find_logs(tmp_path)] == sorted(f"a{s}" for s in READERS)
    assert {kind_of(tmp_path / f"a{s}") for s in READERS if s != ".csv"} == {"can"}
    assert kind_of(tmp_path / "a.csv") == "table"
    (tmp_path / "c.csv").write_text("timestamp,arbitration_id,extended,remote,error,dlc,data\n")
    assert kind_of(tmp_path / "c.csv") == "can"
    with pytest.raises(LogFormatError, match=r"unknown log format '\.txt' \(known: " + ", ".join(sorted(READERS)).replace(".", r"\.")):
        kind_of(tmp_path / "b.txt")


def test_listing_and_fast_reading_blf_and_candump_do_not_import_python_can(tmp_path):
    """`import can` loads asammdf and sympy (~2.5 s): the registry and the fast readers must not need it (a fresh process)."""
    import subprocess
    import sys

    msgs = mixed_messages(50)
    paths = [write(msgs, tmp_path / "a.blf"), write(msgs, tmp_path / "a.log")]
    code = (
        "import sys\n"
        "from pipeline.readers import find_logs, kind_of, read_can_log\n"
        f"logs = find_logs({str(tmp_path)!r})\n"
        "assert {kind_of(p) for p in logs} == {'can'}, logs\n"
        "print([(len(read_can_log(p)[0]), read_can_log(p)[1].reader) for p in logs])\n"
        "print(sorted(m for m in ('can', 'asammdf', 'sympy') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.splitlines()
    assert out == [str([(len(msgs), "fast")] * len(paths)), "[]"]
