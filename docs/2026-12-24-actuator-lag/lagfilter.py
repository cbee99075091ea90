"""Replace the episodes' steer column by its first-order lag f_k = a f_(k-1) + (1 - a) u_k (f_-1 = u_0) per
contiguous segment, a = exp(-0.02 / tau); the manifest rebuilt. Usage: lagfilter.py FOLDER TAU"""

import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy.signal import lfilter

from pipeline.artifacts.folder import build_manifest

folder, tau = Path(sys.argv[1]), float(sys.argv[2])
a = float(np.exp(-0.02 / tau))
for split in ("train", "val", "test"):
    p = folder / f"{split}.parquet"
    t = pq.read_table(p)
    df = t.to_pandas()
    out = df["steer"].to_numpy().copy()
    key = (df["episode"].astype(str) + "/" + df["segment"].astype(str)).to_numpy()
    cuts = np.flatnonzero(key[1:] != key[:-1]) + 1
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(df)]):
        u = df["steer"].to_numpy()[lo:hi]
        out[lo:hi], _ = lfilter([1 - a], [1, -a], u, zi=[a * u[0]])
    t = t.set_column(t.schema.get_field_index("steer"), "steer", pa.array(out))
    pq.write_table(t, p)
    print(split, len(df), "segments", len(cuts) + 1, "max |f-u|", float(np.abs(out - df["steer"].to_numpy()).max()))
m = build_manifest(folder, "episodes")
(folder / "manifest.json").write_text(m.to_json())
