"""The `synth` stage: simulate the synthetic SUV and write its CAN logs, DBC, profile and truth."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import cantools
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.channels import DT
from pipeline.synth.logs import WRITERS, write_log
from pipeline.synth.sensors import Episode, bus_frames
from pipeline.synth.simulate import simulate
from pipeline.synth.vehicle import VehicleParams

PACKAGE_DIR = Path(__file__).parent
DBC_PATH = PACKAGE_DIR / "suv.dbc"
PROFILE_PATH = PACKAGE_DIR / "suv_profile.yaml"
EPOCH0 = 1_700_000_000  # [s] seeded start epochs count from here
TRUTH_COLUMNS = ("t", "x", "y", "yaw", "vx", "vy", "yaw_rate", "steer", "pedal")

Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class SynthConfig:
    """`params.yaml` section `synth`."""

    seed: int = 7
    episodes: int = 20
    duration_s: float = 260.0  # per episode
    format: str = "blf"  # blf | asc | log | trc
    dt_sim: float = 0.002  # [s] RK4 step
    workers: int = 2  # processes writing logs (1 = in-process)

    def __post_init__(self) -> None:
        if self.format not in WRITERS:
            raise ValueError(f"format must be one of {', '.join(WRITERS)}, not {self.format!r}")
        if not (isinstance(self.episodes, int) and self.episodes >= 1):
            raise ValueError(f"episodes must be a positive integer, not {self.episodes!r}")
        if not (1.0 <= float(self.duration_s) <= 36000.0):
            raise ValueError(f"duration_s must be in [1, 36000] s, not {self.duration_s!r}")
        n_sub = DT / float(self.dt_sim) if self.dt_sim > 0 else 0.0
        if not (n_sub >= 2 and abs(n_sub - round(n_sub)) < 1e-9 and round(n_sub) % 2 == 0):
            raise ValueError(f"dt_sim must split {DT} s into an even number of steps (e.g. 0.001, 0.002), not {self.dt_sim!r}")
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise ValueError(f"workers must be a positive integer, not {self.workers!r}")


def episode_name(i: int) -> str:
    return f"suv_{i:03d}"


def start_grid_index(seed: int, episode: int) -> int:
    """Grid index k0 of an episode's first sample: t0 = k0 * DT, one hour apart, a seeded day."""
    seconds = EPOCH0 + (seed % 1000) * 86400 + episode * 3600
    return int(round(seconds / DT))


def _write_episode(job: tuple) -> dict:
    i, rec, cmd, seed, fmt, out_dir, params = job
    name = episode_name(i)
    k0 = start_grid_index(seed, i)
    t0 = k0 * DT
    db = cantools.database.load_file(str(DBC_PATH))
    ep = Episode(rec, cmd, params)
    frames = bus_frames(db, ep, t0, np.random.default_rng([seed, i, 1]))
    log_path = Path(out_dir) / "logs" / f"{name}.{fmt}"
    write_log(frames, log_path, fmt)
    steps = cmd.shape[0]
    truth = {
        "t": (k0 + np.arange(steps, dtype=np.int64)) * DT,
        "x": rec[::2, 0],
        "y": rec[::2, 1],
        "yaw": rec[::2, 2],
        "vx": rec[::2, 3],
        "vy": rec[::2, 4],
        "yaw_rate": rec[::2, 5],
        "steer": cmd[:, 0],
        "pedal": cmd[:, 1],
    }
    table = pa.table({k: pa.array(np.ascontiguousarray(v, dtype=np.float64)) for k, v in truth.items()})
    meta = {"episode": name, "log": f"logs/{name}.{fmt}", "longitudinal": "pedal", "kind": "ground truth (tests/oracles only)"}
    table = table.replace_schema_metadata({"ddk": json.dumps(meta)})
    pq.write_table(table, Path(out_dir) / "truth" / f"{name}.parquet")
    km = float(np.sum(np.hypot(np.diff(truth["x"]), np.diff(truth["y"])))) / 1000.0
    return {
        "name": name,
        "log": log_path.relative_to(out_dir).as_posix(),
        "truth": f"truth/{name}.parquet",
        "t_start": t0,
        "duration_s": (steps - 1) * DT,
        "km": round(km, 4),
        "v_max": round(float(rec[:, 3].max()), 3),
        "frames": frames.counts,
        "frames_total": int(frames.t.size),
    }


def run_synth(config: SynthConfig, out_dir: Path, progress: Progress | None = None) -> dict:
    """Simulate `config.episodes` drives and write, under `out_dir`:
    logs/<episode>.<format>, suv.dbc, suv_profile.yaml, truth/<episode>.parquet, manifest.json.
    Returns the manifest. Same config -> byte-identical files."""
    out_dir = Path(out_dir)
    params = VehicleParams()
    for sub in ("logs", "truth"):
        d = out_dir / sub
        if d.exists():  # stale episodes of a larger earlier run must not survive
            shutil.rmtree(d)
        d.mkdir(parents=True)
    shutil.copyfile(DBC_PATH, out_dir / "suv.dbc")
    shutil.copyfile(PROFILE_PATH, out_dir / "suv_profile.yaml")

    sim_progress = (lambda f: progress("simulate", f)) if progress else None
    sim = simulate(config.episodes, float(config.duration_s), config.seed, config.dt_sim, params, sim_progress)
    jobs = [(i, sim.rec[i], sim.cmd[i], config.seed, config.format, str(out_dir), params) for i in range(config.episodes)]
    entries: list[dict] = []
    workers = min(config.workers, config.episodes, os.cpu_count() or 1)
    if workers <= 1:
        results = map(_write_episode, jobs)
    else:
        pool = ProcessPoolExecutor(max_workers=workers)
        results = pool.map(_write_episode, jobs)
    try:
        for entry in results:
            entries.append(entry)
            if progress:
                progress("write", len(entries) / config.episodes)
    finally:
        if workers > 1:
            pool.shutdown()
    totals: dict[str, int] = {}
    for e in entries:
        for k, v in e["frames"].items():
            totals[k] = totals.get(k, 0) + v
    manifest = {
        # `workers` is left out: it changes how fast, never what is written.
        "config": {k: v for k, v in asdict(config).items() if k != "workers"},
        "vehicle": asdict(params),
        "dbc": "suv.dbc",
        "profile": "suv_profile.yaml",
        "format": config.format,
        "seed": config.seed,
        "episodes": entries,
        "total_km": round(sum(e["km"] for e in entries), 3),
        "total_duration_s": round(sum(e["duration_s"] for e in entries), 3),
        "frames": totals,
    }
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=False) + "\n")
    return manifest
