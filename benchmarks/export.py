"""One DDK step in onnxruntime against the Python predictor's, and the ONNX file's size, for a
default-size DDK (params.yaml `model:`, untrained: size and time do not depend on the weights).

    onnx step    one call of the exported graph (ddk.export.onnx) for one state, onnxruntime (1 thread)
    python step  one step of ddk.model.KoopmanPredictor.predict: a 500-step predict of one window, / 500
    python call  KoopmanPredictor.predict over 1 step (what a per-step caller pays: encode, step, read-out)

Prints the file size, each median and the ratio onnx step / python step. Run:

    python benchmarks/export.py [--params params.yaml] [--repeats 200]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()

    import onnxruntime as ort
    import torch

    from ddk.channels import STATE
    from ddk.export.onnx import export_onnx
    from ddk.model import KoopmanNet, KoopmanPredictor, ModelConfig
    from ddk.normalise import Normalisation
    from pipeline.config import build_section

    torch.set_num_threads(1)
    cfg = build_section(ModelConfig, args.params, "model")
    if cfg.pose == "auto":  # training resolves it; DDK's default is kinematic
        import dataclasses

        cfg = dataclasses.replace(cfg, pose="kinematic")
    torch.manual_seed(0)
    norm = Normalisation(tuple(STATE), ("steer", "pedal"), np.zeros(6), np.full(6, 2.0), np.zeros(2), np.ones(2))
    model = KoopmanPredictor(KoopmanNet(cfg, "ddk"), norm)
    with tempfile.TemporaryDirectory() as tmp:
        path = export_onnx(model, Path(tmp) / "ddk.onnx")
        size = path.stat().st_size
        so = ort.SessionOptions()
        so.intra_op_num_threads = so.inter_op_num_threads = 1
        sess = ort.InferenceSession(str(path), so)
    rng = np.random.default_rng(0)
    hist, u = rng.normal(size=(1, cfg.c, 6)), rng.normal(size=(1, 500, 2))
    feed = {"history": hist, "latent": np.zeros((1, cfg.K)), "state": hist[:, -1], "control": u[:, 0]}
    names = ["latent_next", "state_next"]

    def median(f, reps: int) -> float:
        f()
        t = []
        for _ in range(reps):
            t0 = time.perf_counter()
            f()
            t.append(time.perf_counter() - t0)
        return float(np.median(t))

    onnx_step = median(lambda: sess.run(names, feed), args.repeats)
    py_500 = median(lambda: model.predict(hist, u), max(5, args.repeats // 20)) / 500
    py_call = median(lambda: model.predict(hist, u[:, :1]), args.repeats)
    print(f"default-size DDK (K={cfg.K}, encoder {list(cfg.encoder_hidden)}, decoder {list(cfg.decoder_hidden)}): ONNX file {size / 1024:.1f} KiB")
    print(f"onnx step    {onnx_step * 1e6:9.1f} us")
    print(f"python step  {py_500 * 1e6:9.1f} us  (500-step predict / 500)")
    print(f"python call  {py_call * 1e6:9.1f} us  (predict over 1 step)")
    print(f"ratio onnx step / python step: {onnx_step / py_500:.2f}; onnx step / python call: {onnx_step / py_call:.3f}")


if __name__ == "__main__":
    main()
