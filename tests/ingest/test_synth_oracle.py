"""Oracle: synthetic SUV -> real CAN log (each format) -> ingest recovers the simulator's truth.

Bounds come from the sensor model (white-noise sigma per signal, see the DBC
comments) and the DBC factor, not from what the code happens to produce:
every sample within 6 sigma + one quantisation step + what the timestamp jitter
(<= 0.5 ms) moves a signal + the
linear-interpolation error of 10 ms samples, and the RMS error near the noise level (interpolating two
noisy samples can only shrink it).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.ingest.stage import ingest_log
from pipeline.synth.stage import SynthConfig, run_synth

DEG = np.pi / 180
# channel: (noise sigma in SI, DBC quantisation in SI)
SENSOR = {
    "x": (0.02, 0.012),  # 2 cm INS noise; 1e-7 deg of latitude/longitude is ~1.1 cm
    "y": (0.02, 0.012),
    "yaw": (0.05 * DEG, 0.01 * DEG),
    "vx": (0.02, 0.01),
    "vy": (0.02, 0.01),
    "yaw_rate": (0.1 * DEG, 0.01 * DEG),
    "steer": (0.1 * DEG, 0.1 * DEG),
    "pedal": (0.2 / 100.0, 0.001),  # brake: 0.2 bar of 100 bar full scale; throttle noise-free, 0.1 %
}


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    out = {}
    for fmt in ("blf", "asc", "log", "trc"):
        d = tmp_path_factory.mktemp(fmt)
        run_synth(SynthConfig(seed=5, episodes=1, duration_s=30.0, format=fmt, workers=1, recording="clean"), d)
        out[fmt] = d
    return out


@pytest.mark.parametrize("fmt", ["blf", "asc", "log", "trc"])
def test_ingest_recovers_truth_within_sensor_noise(synth, fmt):
    d = synth[fmt]
    log = next((d / "logs").iterdir())
    rep = ingest_log(log, d / "suv.dbc", d / "suv_profile.yaml", d / "out")
    df = pd.read_parquet(rep.output)
    truth = pd.read_parquet(next((d / "truth").iterdir()))
    j = df.assign(k=np.round(df["t"] / 0.02).astype(int)).merge(
        truth.assign(k=np.round(truth["t"] / 0.02).astype(int)), on="k", suffixes=("", "_true")
    )
    # every truth grid point but the first/last few (no sample on both sides yet) is ingested
    assert len(j) >= len(truth) - 3
    assert rep.segments == 1 and rep.gaps == 0
    for ch, (sigma, quant) in SENSOR.items():
        err = (j[ch] - j[ch + "_true"]).to_numpy()
        if ch == "yaw":
            err = np.angle(np.exp(1j * err))
        # values are sampled at the nominal send time but stamped with up to 0.5 ms of jitter; linear
        # interpolation of 10 ms samples errs by at most a slope change times h/4 (the driver's commands
        # are piecewise linear between 20 ms knots): d2 / 0.02 * 0.0025 with d2 the truth's 2nd difference
        f = j[ch + "_true"].to_numpy()
        interp = np.abs(np.diff(f)).max() / 0.02 * 0.5e-3 + np.abs(np.diff(f, 2)).max() / 8
        assert np.abs(err).max() < 6 * sigma + quant + interp, (fmt, ch, np.abs(err).max())
        assert np.sqrt(np.mean(err**2)) < 1.2 * sigma + quant, (fmt, ch, np.sqrt(np.mean(err**2)))


def test_all_formats_give_the_same_rows(synth):
    frames = {}
    for fmt, d in synth.items():
        log = next((d / "logs").iterdir())
        frames[fmt] = pd.read_parquet(ingest_log(log, d / "suv.dbc", d / "suv_profile.yaml", d / "out2").output)
    base = frames["blf"]
    for fmt, df in frames.items():
        assert len(df) == len(base), fmt
        # ASC/TRC store microsecond timestamps and the same payload bytes: identical values
        np.testing.assert_allclose(df["t"], base["t"], atol=1e-6)
        np.testing.assert_allclose(df[["x", "y", "vx", "yaw_rate", "steer"]], base[["x", "y", "vx", "yaw_rate", "steer"]], atol=1e-4)
