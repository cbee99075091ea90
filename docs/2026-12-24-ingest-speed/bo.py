import sys, tempfile, os, importlib.util, time
from pathlib import Path

root = Path(os.environ["ROOT"])
spec = importlib.util.spec_from_file_location("bi", root / "benchmarks/ingest.py")
bi = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bi)
from pipeline.ingest.stage import find_inputs, ingest_drive
from pipeline.decode.plan import load_dbc
from pipeline.profile.load import load_profile

for kind in sys.argv[1:]:
    d = Path("/tmp/ib/rec") / kind
    stem = "suv_production" if kind == "production" else "suv"
    dbc, profile = d / f"{stem}.dbc", d / f"{stem}_profile.yaml"
    (drive,) = find_inputs([d / "logs"], profile)
    log = sorted((d / "logs").rglob("*.blf"))[0]
    db = load_dbc(dbc)
    prof = load_profile(profile)
    wanted = {(db.get_message_by_name(m).frame_id, db.get_message_by_name(m).is_extended_frame) for m in prof.can_signals()}
    tmp = Path(tempfile.mkdtemp())
    t, _ = bi.best_of(
        {
            "logreader": lambda: bi.log_reader_count(log),
            "decode": lambda: bi.log_reader_decode(log, db, wanted),
            "ingest": lambda: ingest_drive(drive, dbc, profile, tmp),
        },
        7,
    )
    print(f"{kind}: logreader {1000 * t['logreader']:.1f} ms, ingest {1000 * t['ingest']:.1f} ms, ratio {t['logreader'] / t['ingest']:.2f}")
