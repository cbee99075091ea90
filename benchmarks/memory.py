"""Bounded memory on a multi-GB BLF: peak RSS of the chunked reader (and of ingest) against the file's size.

Writes a BLF of --gb gigabytes (the fixture DBC's seven messages at 100 Hz, a smooth drive with half of each payload random, in zlib log
containers like python-can's writer makes, but written in bulk with numpy so that gigabytes take a minute,
not hours), then in a fresh process each:

  reader   for batch in iter_can_log(blf, chunk_frames=--chunk): count the frames and fold them into checksums
  ingest   (--ingest) `ddk ingest --logs blf --workers 1` end to end, reading, screening, decoding and gridding
           --chunk frames at a time and writing its rows a Parquet row group at a time, under an address-space
           cap of --cap-gb so that a whole-file read fails fast instead of swapping the shared machine

and prints each one's peak RSS (VmHWM of the child's address space; ru_maxrss would carry the parent's peak across exec),
its frames/s, and whether the frames equal what was written (count, sum of IDs, first and last timestamp, sum of
payload bytes). Run it at two sizes (--gb 0.1, --gb 0.3): a peak bounded by the chunk does not grow with the file.

Usage: python benchmarks/memory.py [--gb 2] [--chunk 1000000] [--ingest] [--keep PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path
from typing import Any, cast

import cantools
import numpy as np
from ingest import signal_values  # (benchmarks/ingest.py: `python benchmarks/memory.py` puts benchmarks/ first on sys.path)

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures" / "ingest"
CONTAINER = 128 * 1024

OBJ = np.dtype(
    {
        "names": ["sig", "hsize", "hver", "osize", "otype", "flags", "client", "ver", "ticks", "chan", "fl", "dlc", "id", "data"],
        "formats": ["S4", "<u2", "<u2", "<u4", "<u4", "<u4", "<u2", "<u2", "<u8", "<u2", "u1", "u1", "<u4", ("u1", 8)],
        "offsets": [0, 4, 6, 8, 12, 16, 20, 22, 24, 32, 34, 35, 36, 40],
        "itemsize": 48,
    }
)
START = 1_700_000_000.0


def payload_table(n_cycles: int = 6000) -> tuple[np.ndarray, np.ndarray]:
    """IDs and payloads of n_cycles 10 ms cycles of the seven fixture messages (a smooth drive, cantools-encoded)."""
    db = cast(cantools.database.can.Database, cantools.database.load_file(str(FIX / "car.dbc")))  # a DBC, not a CDD
    names = ["INS_Position", "INS_Heading", "INS_Velocity", "ESC_Dynamics", "SAS_Status", "Pedal_Status", "Brake_Status"]
    msgs = [db.get_message_by_name(n) for n in names]
    ids, data = [], []
    for k in range(n_cycles):
        vals = signal_values(k)
        for m in msgs:
            ids.append(m.frame_id)
            data.append(m.encode(vals[m.name]).ljust(8, b"\0"))
    return np.array(ids, np.uint32), np.frombuffer(b"".join(data), np.uint8).reshape(-1, 8)


def write_big_blf(path: Path, gigabytes: float) -> dict:
    """Write until the file reaches `gigabytes`; returns what was written (the oracle of the read)."""
    from can.io.blf import FILE_HEADER_SIZE, FILE_HEADER_STRUCT, timestamp_to_systemtime

    ids, data = payload_table()
    per = len(ids)
    target = int(gigabytes * 1e9)
    stats: dict[str, Any] = {"frames": 0, "id_sum": 0, "byte_sum": 0, "first": None, "last": None}
    uncompressed = 0
    rng = np.random.default_rng(0)
    with open(path, "wb") as f:
        f.write(b"\0" * FILE_HEADER_SIZE)
        tail = b""
        k = 0
        while f.tell() < target:
            rec = np.zeros(per, OBJ)
            rec["sig"], rec["hsize"], rec["hver"], rec["osize"], rec["otype"], rec["flags"] = b"LOBJ", 32, 1, 48, 1, 2
            j = np.arange(per) + k * per
            t_ns = (j // 7) * 10_000_000 + (j % 7) * 1_000_000 + rng.integers(-200_000, 200_000, per)
            rec["ticks"] = t_ns
            noisy = data.copy()  # half of each payload random: compresses about like a real bus (~2-3x), not 6x
            noisy[:, 4:] = rng.integers(0, 256, (per, 4), dtype=np.uint8)
            rec["chan"], rec["dlc"], rec["id"], rec["data"] = 1, 8, ids, noisy
            stats["frames"] += per
            stats["id_sum"] += int(ids.sum(dtype=np.int64))
            stats["byte_sum"] += int(noisy.sum(dtype=np.int64))
            stats["first"] = stats["first"] if stats["first"] is not None else START + int(t_ns[0]) / 1e9
            stats["last"] = START + int(t_ns[-1]) / 1e9
            raw = tail + rec.tobytes()
            for a in range(0, len(raw) - CONTAINER + 1, CONTAINER):
                chunk = raw[a : a + CONTAINER]
                comp = zlib.compress(chunk, 1)
                size = 32 + len(comp)
                f.write(b"LOBJ" + (16).to_bytes(2, "little") + (1).to_bytes(2, "little") + size.to_bytes(4, "little") + (10).to_bytes(4, "little"))
                f.write((2).to_bytes(2, "little") + b"\0" * 6 + len(chunk).to_bytes(4, "little") + b"\0" * 4 + comp + b"\0" * (size % 4))
                uncompressed += len(chunk)
            tail = raw[(len(raw) // CONTAINER) * CONTAINER :]
            k += 1
        if tail:
            comp = zlib.compress(tail, 1)
            size = 32 + len(comp)
            f.write(b"LOBJ" + (16).to_bytes(2, "little") + (1).to_bytes(2, "little") + size.to_bytes(4, "little") + (10).to_bytes(4, "little"))
            f.write((2).to_bytes(2, "little") + b"\0" * 6 + len(tail).to_bytes(4, "little") + b"\0" * 4 + comp + b"\0" * (size % 4))
            uncompressed += len(tail)
        total = f.tell()
        header = [b"LOGG", FILE_HEADER_SIZE, 5, 0, 0, 0, 2, 6, 8, 1, total, uncompressed, stats["frames"], 0]
        header += [*timestamp_to_systemtime(START), *timestamp_to_systemtime(START)]
        f.seek(0)
        f.write(FILE_HEADER_STRUCT.pack(*header))
    stats["file_bytes"] = total
    return stats


CHILD_READER = """
import json, resource, sys, time
def hwm():  # peak RSS of this address space [bytes]
    import re
    return int(re.search(r"VmHWM:\\s+(\\d+) kB", open("/proc/self/status").read()).group(1)) * 1024
import numpy as np
from pipeline.readers import ReadStats, iter_can_log
path, chunk = sys.argv[1], int(sys.argv[2])
t = time.perf_counter(); c = time.process_time()
out = {"frames": 0, "id_sum": 0, "byte_sum": 0, "first": None, "last": None, "chunks": 0, "max_chunk": 0}
stats = ReadStats()
for b in iter_can_log(path, chunk_frames=chunk, stats=stats):
    out["frames"] += len(b); out["chunks"] += 1; out["max_chunk"] = max(out["max_chunk"], len(b))
    out["id_sum"] += int(b.arbitration_id.sum(dtype=np.int64))
    out["byte_sum"] += int(b.data[:, :8].sum(dtype=np.int64))
    out["first"] = out["first"] if out["first"] is not None else float(b.timestamp[0])
    out["last"] = float(b.timestamp[-1])
out.update(wall=time.perf_counter() - t, cpu=time.process_time() - c, peak_rss=hwm(), reader=stats.reader)
print(json.dumps(out))
"""

CHILD_INGEST = """
import json, resource, sys, time
def hwm():  # peak RSS of this address space [bytes]
    import re
    return int(re.search(r"VmHWM:\\s+(\\d+) kB", open("/proc/self/status").read()).group(1)) * 1024
blf, out, cap_gb, dbc, profile, chunk = sys.argv[1:7]
cap = int(float(cap_gb) * 2**30)
resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
import pipeline.ingest.sources as sources
sources.CHUNK_FRAMES = int(chunk)  # the chunk ingest reads, screens, decodes and grids at a time
from pipeline.cli import main
sys.argv = ["ddk", "ingest", "--logs", blf, "--dbc", dbc, "--profile", profile, "--out", out, "--workers", "1"]
t = time.perf_counter(); c = time.process_time()
code = 0
try:
    main()
except SystemExit as exc:
    code = exc.code if isinstance(exc.code, int) else 1
except MemoryError:
    code = "MemoryError under the address-space cap"
out_ = {"exit": code, "wall": time.perf_counter() - t, "cpu": time.process_time() - c, "peak_rss": hwm()}
if code == 0:
    total = json.load(open(out + "/report.json"))["total"]
    out_.update(frames=total["frames_read"], rows=total["rows"])
print(json.dumps(out_))
"""


def run_child(code: str, *args: str, cwd: Path = ROOT) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, cwd=cwd)
    try:
        out = json.loads(res.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"error": (res.stderr.strip().splitlines() or ["?"])[-1]}
    if res.returncode != 0 or out.get("exit", 0) != 0:
        return {"error": f"exit {out.get('exit', res.returncode)}: " + (res.stderr.strip().splitlines() or ["?"])[-1]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gb", type=float, default=2.0, help="size of the BLF to write [GB]")
    ap.add_argument("--chunk", type=int, default=1_000_000, help="frames per chunk")
    ap.add_argument("--ingest", action="store_true", help="also ingest the BLF end to end (needs the chunked ingest)")
    ap.add_argument("--cap-gb", type=float, default=4.0, help="address-space cap of the ingest child [GiB]")
    ap.add_argument("--keep", type=Path, help="write the BLF here (reused with its .json oracle when present)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="ddk-mem-"))
    blf = args.keep or tmp / "big.blf"
    oracle_file = blf.with_suffix(".json")
    try:
        t = time.perf_counter()
        if blf.exists() and oracle_file.exists():
            want = json.loads(oracle_file.read_text())
        else:
            want = write_big_blf(blf, args.gb)
            oracle_file.write_text(json.dumps(want))
        print(f"BLF {blf.name}: {want['file_bytes'] / 1e9:.2f} GB, {want['frames']:,} frames (written/found in {time.perf_counter() - t:.0f} s)")
        got = run_child(CHILD_READER, str(blf), str(args.chunk))
        if "error" in got:
            print(f"reader: {got['error']}")
            sys.exit(1)
        same = (
            all(got[k] == want[k] for k in ("frames", "id_sum", "byte_sum"))
            and abs(got["first"] - want["first"]) < 1e-6
            and abs(got["last"] - want["last"]) < 1e-6
        )
        print(
            f"reader  chunks of {args.chunk:,}: peak RSS {got['peak_rss'] / 2**20:,.0f} MiB for a {want['file_bytes'] / 2**30:.2f} GiB file; "
            f"{got['frames'] / got['cpu']:,.0f} frames/s (CPU), {got['frames'] / got['wall']:,.0f} (wall); {got['chunks']} chunks, largest {got['max_chunk']:,}; "
            f"frames {'equal what was written' if same else 'DIFFER from what was written'} (count, ID sum, byte sum, first/last time); reader {got['reader']}"
        )
        if args.ingest:
            out = tmp / "out"
            # in the temporary folder: no ./params.yaml, the built-in defaults and the paths given
            res = run_child(
                CHILD_INGEST, str(blf), str(out), str(args.cap_gb), str(FIX / "car.dbc"), str(FIX / "profile.yaml"), str(args.chunk), cwd=tmp
            )
            if "error" in res:
                print(f"ingest: {res['error']}")
                sys.exit(1)
            print(
                f"ingest  `ddk ingest` end to end, chunks of {args.chunk:,}: peak RSS {res['peak_rss'] / 2**20:,.0f} MiB for a "
                f"{want['file_bytes'] / 2**30:.2f} GiB file; {res['frames'] / res['cpu']:,.0f} frames/s (CPU), {res['frames'] / res['wall']:,.0f} (wall); "
                f"{res['rows']:,} rows; frames read {'equal' if res['frames'] == want['frames'] else 'DIFFER from'} the frames written"
            )
        if not same:
            sys.exit(1)
    finally:
        if not args.keep:
            for p in tmp.rglob("*"):
                if p.is_file():
                    p.unlink()
        resource.getrusage(resource.RUSAGE_SELF)


if __name__ == "__main__":
    main()
