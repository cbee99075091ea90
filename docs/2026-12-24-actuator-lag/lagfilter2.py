"""lagfilter.py for several columns: lagfilter2.py FOLDER COL=TAU ..."""

import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy.signal import lfilter

from pipeline.artifacts.folder import build_manifest

folder = Path(sys.argv[1])
taus = {a.split("=")[0]: float(a.split("=")[1]) for a in sys.argv[2:]}
for split in ("train", "val", "test"):
    p = folder / f"{split}.parquet"
    t = pq.read_table(p)
    df = t.to_pandas()
    key = (df["episode"].astype(str) + "/" + df["segment"].astype(str)).to_numpy()
    cuts = np.flatnonzero(key[1:] != key[:-1]) + 1
    for col, tau in taus.items():
        a = float(np.exp(-0.02 / tau))
        src = df[col].to_numpy()
        out = src.copy()
        for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(df)]):
            out[lo:hi], _ = lfilter([1 - a], [1, -a], src[lo:hi], zi=[a * src[lo]])
        t = t.set_column(t.schema.get_field_index(col), col, pa.array(out))
    pq.write_table(t, p)
(folder / "manifest.json").write_text(build_manifest(folder, "episodes").to_json())
