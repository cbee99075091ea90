"""Small ingested logs (docs/contracts.md 'Ingest output') with exactly known motion, for stage tests.

Each segment is a constant-turn-rate, constant-velocity arc (straight when the
turn rate is 0), sampled exactly on the 20 ms grid, so that a closed-form
predictor is an exact oracle for it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.channels import DT


def arc(n: int, x0: float, y0: float, yaw0: float, vx: float, vy: float, r: float, k0: int = 0) -> pd.DataFrame:
    """n grid rows of an exact CTRV arc starting at grid index k0."""
    k = np.arange(n)
    t = k * DT
    yaw = yaw0 + r * t
    # position = integral of R(yaw(t)) [vx, vy]; closed form, with the r -> 0 limit.
    if abs(r) < 1e-12:
        ix, iy = t * np.cos(yaw0), t * np.sin(yaw0)
        jx, jy = -t * np.sin(yaw0), t * np.cos(yaw0)
    else:
        ix, iy = (np.sin(yaw) - np.sin(yaw0)) / r, (np.cos(yaw0) - np.cos(yaw)) / r
        jx, jy = -iy, ix  # rotating the body velocity by 90 degrees rotates the integral
    x = x0 + vx * ix + vy * jx
    y = y0 + vx * iy + vy * jy
    return pd.DataFrame(
        {
            "t": (k0 + k) * DT + 1.7e9,
            "x": x,
            "y": y,
            "yaw": yaw,
            "vx": np.full(n, vx),
            "vy": np.full(n, vy),
            "yaw_rate": np.full(n, r),
            "steer": 0.3 * np.sin(0.5 * t + x0),
            "pedal": 0.5 * np.cos(0.3 * t + y0),
        }
    )


def write_log(path: Path, segments: list[pd.DataFrame], longitudinal: str = "pedal", seal: bool = True) -> Path:
    """One ingested Parquet: segments numbered 0.., a time gap between them, `ddk` metadata; its folder
    sealed again as an ingest output (`seal_ingested`) unless `seal` is False."""
    parts, k0 = [], 0
    for i, seg in enumerate(segments):
        seg = seg.copy()
        seg["t"] = (k0 + np.arange(len(seg))) * DT + 1.7e9
        k0 += len(seg) + 10  # a 0.2 s gap
        seg.insert(1, "segment", np.int32(i))
        parts.append(seg)
    df = pd.concat(parts, ignore_index=True)
    if longitudinal != "pedal":
        df = df.rename(columns={"pedal": longitudinal})
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = {"log": str(path), "profile": "test", "longitudinal": longitudinal}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"ddk": json.dumps(meta).encode()})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    if seal:
        seal_ingested(path.parent)
    return path


def make_logs(folder: Path, n_logs: int = 6, rows: int = 240, seed: int = 0, straight: bool = False) -> list[Path]:
    """n_logs logs of two arc segments each, with varied headings, speeds and turn rates."""
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(n_logs):
        segs = []
        for _ in range(2):
            segs.append(
                arc(
                    rows,
                    x0=rng.uniform(-500, 500),
                    y0=rng.uniform(-500, 500),
                    yaw0=rng.uniform(-np.pi, np.pi),
                    vx=rng.uniform(3, 25),
                    vy=0.0 if straight else rng.uniform(-0.5, 0.5),
                    r=0.0 if straight else rng.uniform(-0.3, 0.3),
                )
            )
        paths.append(write_log(folder / f"log{i:02d}.parquet", segs, seal=False))
    seal_ingested(folder)
    return paths


def seal_ingested(folder: Path) -> Path:
    """Seal a folder of hand-written ingested logs as the ingest stage does (written anew, manifest last)."""
    from tests.helpers.artifacts import seal

    return seal(folder, "ingest")


# ---------------------------------------------------------------- oracle predictors (ddk.predictor.Predictor)


def ctrv_rollout(s0: np.ndarray, horizon: int) -> np.ndarray:
    """(B, 6) -> (B, H+1, 6): exact constant-turn-rate, constant-velocity motion, in s0's frame."""
    t = DT * np.arange(horizon + 1)[None, :]
    x0, y0, yaw0, vx, vy, r = (s0[:, i, None] for i in range(6))
    yaw = yaw0 + r * t
    small = np.abs(r) < 1e-12
    rs = np.where(small, 1.0, r)
    ix = np.where(small, t * np.cos(yaw0), (np.sin(yaw) - np.sin(yaw0)) / rs)
    iy = np.where(small, t * np.sin(yaw0), (np.cos(yaw0) - np.cos(yaw)) / rs)
    out = np.empty((s0.shape[0], horizon + 1, 6))
    out[..., 0] = x0 + vx * ix - vy * iy
    out[..., 1] = y0 + vx * iy + vy * ix
    out[..., 2] = yaw
    out[..., 3:] = s0[:, None, 3:]
    return out


class CtrvOracle:
    """Exact on the synthetic arcs: RMSE 0. `bias` is added to every predicted step."""

    kind = "test_ctrv"

    def __init__(self, bias: np.ndarray | None = None, subsystem_bias: np.ndarray | None = None, eigenvalues: np.ndarray | None = None) -> None:
        self.bias = np.zeros(6) if bias is None else np.asarray(bias, dtype=float)
        self.sub_bias = subsystem_bias
        if eigenvalues is not None:
            self.eigenvalues = np.asarray(eigenvalues)

    @property
    def history(self) -> int:
        return 1

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        assert states.shape[1] == 1 and controls.shape[0] == states.shape[0]
        return ctrv_rollout(states[:, -1], controls.shape[1]) + self.bias

    def save(self, directory: Path) -> None:
        from ddk.modelfile import write_config

        write_config(directory, {"kind": self.kind, "bias": self.bias.tolist()})


class CtrvWithSubsystem(CtrvOracle):
    has_subsystem = True  # ddk.predictor.Subsystem

    def predict_subsystem(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        return ctrv_rollout(states[:, -1], controls.shape[1]) + self.sub_bias


class FiniteDifferenceOracle:
    """History c = 3: velocity in the vehicle frame from states[-3] -> states[-1]; exact on straight lines
    only if the history frames are the right ones, in the right frame."""

    kind = "test_fd"

    @property
    def history(self) -> int:
        return 3

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        assert states.shape[1] == 3
        v = (states[:, -1, :2] - states[:, 0, :2]) / (2 * DT)  # (B, 2)
        t = DT * np.arange(controls.shape[1] + 1)[None, :, None]
        out = np.repeat(states[:, -1:, :], controls.shape[1] + 1, axis=1)
        out[..., :2] = states[:, -1, None, :2] + v[:, None, :] * t
        return out

    def save(self, directory: Path) -> None:
        raise NotImplementedError


class ZeroPredictor:
    """Predicts the vehicle-frame origin at rest: its error is minus the true state in the vehicle frame."""

    kind = "test_zero"

    @property
    def history(self) -> int:
        return 1

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        return np.zeros((states.shape[0], controls.shape[1] + 1, 6))

    def save(self, directory: Path) -> None:
        raise NotImplementedError


def load_oracle(directory: Path) -> CtrvOracle:
    """Registry loader for `test_ctrv` model directories."""
    cfg = json.loads((Path(directory) / "config.json").read_text())
    return CtrvOracle(bias=np.array(cfg["bias"]))
