"""Clock-offset estimation (pipeline/ingest/drive.py) on production recordings: accuracy and speed.

Writes `--drives` production drives, decodes the ESC's yaw rate and wheel speeds
with python-can + cantools (received frames on the powertrain bus with a valid
CRC), and estimates the INS clock offset against recording.json's:

- accuracy per alignment signal: yaw rate (what the production profile uses)
  and the mean wheel speed against the INS's 2-D speed (biased by tyre slip);
- time of `estimate_offset` against a baseline measured in the same run: the
  direct Pearson scan (`np.corrcoef` per lag) on the same 10 ms grids over the
  lags within +-`--scan-s` of the truth only; the FFT estimate searches every lag.

    .venv/bin/python benchmarks/clock_offset.py --drives 6 --duration 260
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import cast

import can
import cantools
import numpy as np
import pandas as pd

from pipeline.artifacts.synth import SynthEpisode, read_synth
from pipeline.ingest.drive import GRID_S, _uniform, estimate_offset
from pipeline.synth import SynthConfig, run_synth


def _crc_ok(data: bytes) -> bool:
    crc = 0xFF
    for byte in data[:7]:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF == data[7]


def _decode(root: Path, ep: SynthEpisode) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    db = cast(cantools.database.can.Database, cantools.database.load_file(str(root / "suv_production.dbc")))  # a DBC, not a CDD
    esc, ws = db.get_message_by_name("ESC_Dynamics"), db.get_message_by_name("ESC_WheelSpeeds")
    out: dict[str, tuple[list, list]] = {"yaw": ([], []), "wheels": ([], [])}
    for msg in can.LogReader(str(root / ep.log)):
        if msg.channel != "can0" or not msg.is_rx or msg.is_extended_id:
            continue
        data = bytes(msg.data)
        if msg.arbitration_id == esc.frame_id and _crc_ok(data):
            out["yaw"][0].append(msg.timestamp)
            out["yaw"][1].append(-cast("dict[str, float]", esc.decode(data))["YawRate"])  # the INS's is clockwise positive
        elif msg.arbitration_id == ws.frame_id:
            d = cast("dict[str, float]", ws.decode(data))
            out["wheels"][0].append(msg.timestamp)
            out["wheels"][1].append(np.mean([d[f"WheelSpeed{c}"] for c in ("FL", "FR", "RL", "RR")]) / 3.6)
    return {k: (np.array(t), np.array(v)) for k, (t, v) in out.items()}


def _direct_scan(rt, rv, st, sv, truth: float, scan_s: float) -> float:
    """Baseline: the Pearson correlation at every 10 ms lag within +-scan_s of the truth, one corrcoef per lag."""
    h = GRID_S
    ta, a, wa = _uniform(rt, rv, h)
    tb, b, wb = _uniform(st, sv, h)
    centre = int(round((truth + tb - ta) / h))
    best, best_lag = -2.0, centre
    for lag in range(centre - int(scan_s / h), centre + int(scan_s / h) + 1):
        i0, i1 = max(0, lag), min(len(a), len(b) + lag)
        if i1 - i0 < 100:
            continue
        x, y = a[i0:i1], b[i0 - lag : i1 - lag]
        ok = (wa[i0:i1] > 0) & (wb[i0 - lag : i1 - lag] > 0)
        c = np.corrcoef(x[ok], y[ok])[0, 1]
        if c > best:
            best, best_lag = c, lag
    return best_lag * h + ta - tb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drives", type=int, default=6)
    ap.add_argument("--duration", type=float, default=260.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--scan-s", type=float, default=5.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        run_synth(SynthConfig(seed=args.seed, episodes=args.drives, duration_s=args.duration, format="log", workers=1, recording="production"), root)
        recording = read_synth(root).recording
        errors: dict[str, list[float]] = {"yaw rate": [], "wheel speed": []}
        t_fft = t_direct = 0.0
        for ep in recording.episodes:
            assert ep.ins is not None and ep.ins_clock_offset_s is not None  # a production recording's
            sig = _decode(root, ep)
            ins = pd.read_csv(root / ep.ins)
            ti = ins["Time (UTC s)"].to_numpy()
            truth = ep.ins_clock_offset_s
            for label, key, col in (("yaw rate", "yaw", "AngRateZ (deg/s)"), ("wheel speed", "wheels", "Speed2D (m/s)")):
                start = time.perf_counter()
                est = estimate_offset(*sig[key], ti, ins[col].to_numpy())
                if key == "yaw":
                    t_fft += time.perf_counter() - start
                    start = time.perf_counter()
                    _direct_scan(*sig[key], ti, ins[col].to_numpy(), truth, args.scan_s)
                    t_direct += time.perf_counter() - start
                errors[label].append(1e3 * (est.offset_s - truth))
        print(f"{args.drives} production drives of {args.duration:g} s (seed {args.seed}); estimated - true INS clock offset [ms]:")
        for label, e_list in errors.items():
            e = np.array(e_list)
            print(f"  {label:12s} mean {e.mean():+8.2f}  |max| {np.abs(e).max():7.2f}  per drive: {' '.join(f'{v:+.2f}' for v in e)}")
        print(
            f"estimate_offset (FFT, every lag, refined): {t_fft / args.drives * 1e3:.1f} ms per drive; "
            f"direct scan of +-{args.scan_s:g} s only: {t_direct / args.drives * 1e3:.1f} ms per drive; ratio {t_direct / t_fft:.1f}x"
        )


if __name__ == "__main__":
    main()
