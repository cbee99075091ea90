"""Ingest against python-can's LogReader as benchmarks/ingest.py times it (its `best_of`, best of 7), on cached
recordings, for the tree at $ROOT (scratch: run before and after alternately, PYTHONPATH=$ROOT as well).

    ROOT=/path/to/tree PYTHONPATH=/path/to/tree python bo.py production clean
(the recordings under /tmp/ib/rec/<kind>: pipeline.synth's run_synth(seed=3, episodes=1, duration_s=120, recording=kind))
"""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
from pathlib import Path

from pipeline.decode.plan import load_dbc
from pipeline.ingest.stage import find_inputs, ingest_drive
from pipeline.profile.load import load_profile


def main() -> None:
    root = Path(os.environ["ROOT"])
    spec = importlib.util.spec_from_file_location("bi", root / "benchmarks/ingest.py")
    assert spec is not None and spec.loader is not None
    bi = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bi)
    for kind in sys.argv[1:]:
        d = Path("/tmp/ib/rec") / kind
        stem = "suv_production" if kind == "production" else "suv"
        dbc, profile = d / f"{stem}.dbc", d / f"{stem}_profile.yaml"
        (drive,) = find_inputs([d / "logs"], profile)
        log = sorted((d / "logs").rglob("*.blf"))[0]
        db = load_dbc(dbc)
        wanted = {(db.get_message_by_name(m).frame_id, db.get_message_by_name(m).is_extended_frame) for m in load_profile(profile).can_signals()}
        tmp = Path(tempfile.mkdtemp())
        contenders = {
            "logreader": lambda log=log: bi.log_reader_count(log),
            "decode": lambda log=log, db=db, wanted=wanted: bi.log_reader_decode(log, db, wanted),
            "ingest": lambda drive=drive, dbc=dbc, profile=profile, tmp=tmp: ingest_drive(drive, dbc, profile, tmp),
        }
        t, _ = bi.best_of(contenders, 7)
        print(f"{kind}: logreader {1000 * t['logreader']:.1f} ms, ingest {1000 * t['ingest']:.1f} ms, ratio {t['logreader'] / t['ingest']:.2f}")


if __name__ == "__main__":
    main()
