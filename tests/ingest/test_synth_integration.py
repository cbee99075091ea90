"""Ingest of the synthetic SUV's own log (its DBC and profile) against the simulator's ground truth."""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.ingest.stage import ingest_log
from pipeline.synth import stage


def test_synth_log_ingests_onto_its_truth(tmp_path):
    manifest = stage.run_synth(stage.SynthConfig(seed=3, episodes=1, duration_s=12.0, workers=1, recording="clean"), tmp_path)
    log = sorted((tmp_path / "logs").iterdir())[0]
    rep = ingest_log(log, tmp_path / "suv.dbc", tmp_path / "suv_profile.yaml", tmp_path / "out")
    assert rep.frames_read == sum(manifest["frames"].values())
    assert rep.frames_read == rep.frames_decoded + sum(rep.rejected.values())
    # frames of IDs the DBC lacks are counted, never decoded
    dbc_names = {m.name for m in __import__("cantools").database.load_file(str(tmp_path / "suv.dbc")).messages}
    assert rep.rejected["unknown_id"] == sum(v for k, v in manifest["frames"].items() if k not in dbc_names)
    df = pd.read_parquet(rep.output)
    truth = pd.read_parquet(sorted((tmp_path / "truth").iterdir())[0])
    j = df.assign(k=np.round(df["t"], 6)).merge(truth.assign(k=np.round(truth["t"], 6)), on="k", suffixes=("", "_true"))
    assert len(j) == len(df) >= len(truth) - 5  # ingest lands on the truth's grid times
    # sensors add noise and quantisation, so the bounds are the sensor's, not the DBC's
    bounds = {"x": 0.5, "y": 0.5, "yaw": 0.02, "vx": 0.2, "vy": 0.2, "yaw_rate": 0.02, "steer": 0.05, "pedal": 0.05}
    for c, b in bounds.items():
        d = j[c] - j[c + "_true"]
        if c == "yaw":
            d = np.angle(np.exp(1j * d))
        assert np.abs(d).max() < b, c
