"""The `synth` stage: simulate the synthetic SUV and write its CAN logs, DBC, profile and truth."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Annotated, Literal

import cantools
import numpy as np
import pyarrow as pa

from ddk.config import Bool, FiniteFloat, Length, NonNegativeInt, Number, PositiveFloat, PositiveInt, config
from pipeline.artifacts import synth as artifact
from pipeline.channels import DT
from pipeline.errors import ConfigError
from pipeline.synth import production, sensor_errors
from pipeline.synth.logs import write_log
from pipeline.synth.sensors import Episode, bus_frames
from pipeline.synth.simulate import excited, limited, simulate
from pipeline.synth.vehicle import VehicleParams
from pipeline.workers import process_pool

PACKAGE_DIR = Path(__file__).parent
DBC_PATH = PACKAGE_DIR / "suv.dbc"
PROFILE_PATH = PACKAGE_DIR / "suv_profile.yaml"
PRODUCTION_DBC_PATH = PACKAGE_DIR / "suv_production.dbc"
PRODUCTION_PROFILE_PATH = PACKAGE_DIR / "suv_production_profile.yaml"
RECORDINGS = ("clean", "production")
# config keys a clean recording.json leaves out (it stays as it was before them)
PRODUCTION_ONLY = ("ins_rate_hz", "ins_lever_arm", "lever_arm_declared", "vy_estimator", "vx_scale_error", "yaw_rate_bias")
EPOCH0 = 1_700_000_000  # [s] seeded start epochs count from here
TRUTH_COLUMNS = artifact.TRUTH_COLUMNS

Progress = Callable[[str, float], None]


@config(section="synth")
class SynthConfig:
    """`params.yaml` section `synth`: the synthetic SUV's drives and how they are recorded."""

    seed: NonNegativeInt = 7
    episodes: PositiveInt = 20
    duration_s: Annotated[float, Number(ge=1.0, le=36000.0)] = 260.0  # [s] per episode; kept as given (260 stays 260 in recording.json)
    format: Literal["blf", "asc", "log", "trc"] = "blf"  # pipeline.synth.logs.WRITERS
    dt_sim: PositiveFloat = 0.002  # [s] RK4 step; splits 20 ms into an even number of steps
    workers: PositiveInt = 2  # processes writing logs (1 = in-process)
    recording: Literal["clean", "production"] = "production"  # production: as a real car logs | clean (pipeline/synth/production.py)
    ins_rate_hz: Annotated[float, Number(gt=0)] = 50.0  # [Hz] production: rate of the INS export
    # production: the sensors that disagree (pipeline/synth/sensor_errors.py); each switched off by its zero / false
    # The INS on the boot floor, just ahead of the rear axle (lr = 1.55 m) and off the centre line, as test cars carry it.
    ins_lever_arm: Annotated[tuple[FiniteFloat, ...], Length(2)] = (-1.4, 0.3)  # [m] body frame: forward, left (sensor_errors.A_REAL_CAR)
    # The production profile states the arm (`position_lever_arm`), as a car whose INS mounting is in its configuration:
    # ingest then moves x/y to the reference point. false: x/y stay the INS's point (a user who does not know the arm).
    lever_arm_declared: Bool = True
    vy_estimator: Bool = True  # vy from an estimator: lagged, scaled, biased, noisy
    vx_scale_error: Annotated[float, Number(ge=-0.1, le=0.1)] = 0.01  # tyre radius: wheel speeds and vx read 1 + this times the truth
    yaw_rate_bias: Annotated[float, Number(ge=0.0, le=0.1)] = 0.003  # [rad/s] largest ESC gyro bias per drive (seeded sign, half to all of it)
    excitation: Annotated[float, Number(ge=0.0, le=4.0)] = 0.0  # [m/s^2] steering excitation of every third drive (0 = off)
    # Every fourth drive cornering and braking up to this, the tyres' limit mu g being 8.8 m/s^2; 0 = none, the default
    # (it did not pay on the default data: docs/2026-12-24-limit-drives.md).
    limit_drives: Annotated[float, Number(ge=0.0, le=8.8)] = 0.0  # [m/s^2] (pipeline/synth/simulate.py)

    def __post_init__(self) -> None:
        step_ms = 1000.0 / self.ins_rate_hz
        if not (1.0 <= step_ms <= 1000.0 and abs(step_ms - round(step_ms)) < 1e-9):
            raise ConfigError(
                f"synth.ins_rate_hz: a rate whose period is a whole number of milliseconds is needed (e.g. 50, 100), not {self.ins_rate_hz!r}"
            )
        n_sub = DT / float(self.dt_sim)
        if not (n_sub >= 2 and abs(n_sub - round(n_sub)) < 1e-9 and round(n_sub) % 2 == 0):
            raise ConfigError(f"synth.dt_sim: must split {DT} s into an even number of steps (e.g. 0.001, 0.002), not {self.dt_sim!r}")


def episode_name(i: int) -> str:
    return f"suv_{i:03d}"


def start_grid_index(seed: int, episode: int) -> int:
    """Grid index k0 of an episode's first sample: t0 = k0 * DT, one hour apart, a seeded day."""
    seconds = EPOCH0 + (seed % 1000) * 86400 + episode * 3600
    return int(round(seconds / DT))


def _truth_table(rec: np.ndarray, cmd: np.ndarray, k0: int, meta: dict) -> pa.Table:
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
    return table.replace_schema_metadata({"ddk": json.dumps(meta)})


def _write_production_episode(job: tuple) -> dict:
    """One production drive: logs/<drive>/<drive>.<fmt> (both buses) + <drive>_ins.csv, truth on the CAN clock."""
    _, i, rec, cmd, seed, fmt, out_dir, params, ins_rate_hz, effects = job
    name = episode_name(i)
    out_dir = Path(out_dir)
    rng = np.random.default_rng([seed, i, 2])
    errors_rng = np.random.default_rng([seed, i, 3])  # its own stream: the recording's others stay as they were
    lever_arm, vy_estimator, vx_scale_error, yaw_rate_bias = effects
    errors = sensor_errors.draw(lever_arm, vy_estimator, vx_scale_error, yaw_rate_bias, errors_rng)
    k0 = production.boot_start(rng)
    t0 = k0 * DT
    db = cantools.database.load_file(str(PRODUCTION_DBC_PATH))
    ep = Episode(rec, cmd, params)
    log = production.production_frames(db, ep, t0, rng, errors)
    drive = out_dir / "logs" / name
    drive.mkdir(parents=True)
    log_path = drive / f"{name}.{fmt}"
    write_log(log.frames, log_path, fmt)
    clock = production.ins_clock(EPOCH0 + (seed % 1000) * 86400 + i * 3600, rng)
    text, ins = production.ins_export(ep, t0, clock, ins_rate_hz, rng, errors, errors_rng)
    ins_path = drive / f"{name}_ins.csv"
    ins_path.write_text(text)
    meta = {"episode": name, "drive": f"logs/{name}", "longitudinal": "pedal", "clock": "CAN boot clock", "kind": "ground truth (tests/oracles only)"}
    table = _truth_table(rec, cmd, k0, meta)
    artifact.write_truth(table, out_dir / "truth" / f"{name}.parquet")
    x, y = table.column("x").to_numpy(), table.column("y").to_numpy()
    return {
        "name": name,
        "drive": f"logs/{name}",
        "log": log_path.relative_to(out_dir).as_posix(),
        "ins": ins_path.relative_to(out_dir).as_posix(),
        "truth": f"truth/{name}.parquet",
        "t_start": t0,
        "clock": "boot",  # CAN timestamps: seconds since the ECUs booted
        "duration_s": (cmd.shape[0] - 1) * DT,
        "km": round(float(np.sum(np.hypot(np.diff(x), np.diff(y)))) / 1000.0, 4),
        "v_max": round(float(rec[:, 3].max()), 3),
        "frames": log.frames.counts,
        "frames_total": int(log.frames.t.size),
        "streams": log.streams,
        "faults": log.faults,
        "rejects": log.rejects,
        "ins_export": ins,
        "ins_clock_offset_s": ins["clock_offset_s"],
        "sensor_errors": errors.as_dict(),
    }


def _write_episode(job: tuple) -> dict:
    if job[0] == "production":
        return _write_production_episode(job)
    _, i, rec, cmd, seed, fmt, out_dir, params = job
    name = episode_name(i)
    k0 = start_grid_index(seed, i)
    t0 = k0 * DT
    db = cantools.database.load_file(str(DBC_PATH))
    ep = Episode(rec, cmd, params)
    frames = bus_frames(db, ep, t0, np.random.default_rng([seed, i, 1]))
    log_path = Path(out_dir) / "logs" / f"{name}.{fmt}"
    write_log(frames, log_path, fmt)
    steps = cmd.shape[0]
    meta = {"episode": name, "log": f"logs/{name}.{fmt}", "longitudinal": "pedal", "kind": "ground truth (tests/oracles only)"}
    table = _truth_table(rec, cmd, k0, meta)
    artifact.write_truth(table, Path(out_dir) / "truth" / f"{name}.parquet")
    truth = {c: table.column(c).to_numpy() for c in ("x", "y")}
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


def declares_lever_arm(config: SynthConfig) -> bool:
    """Whether the production profile `config` writes states the INS's lever arm (`position_lever_arm`)."""
    return bool(config.lever_arm_declared) and tuple(config.ins_lever_arm) != (0.0, 0.0)


def lever_arm_line(arm: tuple[float, ...]) -> str:
    """The production profile's `position_lever_arm` line for the INS's arm (forward, left) [m]."""
    return f"position_lever_arm: {{forward: {float(arm[0])!r}, left: {float(arm[1])!r}}}   # the INS's mounting (synth.ins_lever_arm)\n"


def run_synth(config: SynthConfig, out_dir: Path, progress: Progress | None = None) -> dict:
    """Simulate `config.episodes` drives and write `out_dir` as one sealed folder (pipeline/artifacts/synth.py):
    truth/<episode>.parquet, recording.json and
    - clean: logs/<episode>.<format>, suv.dbc, suv_profile.yaml;
    - production: logs/<episode>/ (<episode>.<format>, <episode>_ins.csv), suv_production.dbc,
      suv_production_profile.yaml.
    Returns the recording. Same config -> byte-identical files."""
    params = VehicleParams()
    dbc, profile = (DBC_PATH, PROFILE_PATH) if config.recording == "clean" else (PRODUCTION_DBC_PATH, PRODUCTION_PROFILE_PATH)
    sim_progress = (lambda f: progress("simulate", f)) if progress else None
    excite, limit = float(config.excitation), float(config.limit_drives)
    sim = simulate(config.episodes, float(config.duration_s), config.seed, config.dt_sim, params, sim_progress, excite, limit)
    # The folder is written whole, so nothing of an earlier run (more episodes, the other recording) survives.
    with artifact.writer(out_dir) as w:
        tmp = w.path
        for sub in (artifact.LOGS, artifact.TRUTH):
            (tmp / sub).mkdir()
        shutil.copyfile(dbc, tmp / dbc.name)
        shutil.copyfile(profile, tmp / profile.name)
        if config.recording == "production" and declares_lever_arm(config):
            with open(tmp / profile.name, "a", encoding="utf-8") as f:
                f.write(lever_arm_line(config.ins_lever_arm))
        effects = (config.ins_lever_arm, config.vy_estimator, float(config.vx_scale_error), float(config.yaw_rate_bias))
        extra = (float(config.ins_rate_hz), effects) if config.recording == "production" else ()
        jobs = [(config.recording, i, sim.rec[i], sim.cmd[i], config.seed, config.format, str(tmp), params, *extra) for i in range(config.episodes)]
        entries = _write_episodes(jobs, config.workers, progress)
        recording = _recording(config, params, dbc, profile, entries)
        artifact.write_recording(w, recording)
    return recording


def _write_episodes(jobs: list[tuple], workers: int, progress: Progress | None) -> list[dict]:
    entries: list[dict] = []
    workers = min(workers, len(jobs), os.cpu_count() or 1)
    results: Iterator[dict]
    if workers <= 1:
        results = map(_write_episode, jobs)
    else:
        pool = process_pool(workers)
        results = pool.map(_write_episode, jobs)
    try:
        for entry in results:
            entries.append(entry)
            if progress:
                progress("write", len(entries) / len(jobs))
    finally:
        if workers > 1:
            pool.shutdown()
    return entries


def _recording(config: SynthConfig, params: VehicleParams, dbc: Path, profile: Path, entries: list[dict]) -> dict:
    totals: dict[str, int] = {}
    for e in entries:
        for k, v in e["frames"].items():
            totals[k] = totals.get(k, 0) + v
    excited_drives = [e["name"] for i, e in enumerate(entries) if config.excitation > 0.0 and excited(i)]
    limit_drives = [e["name"] for i, e in enumerate(entries) if config.limit_drives > 0.0 and limited(i)]
    # A key that changes no drive is left out: the drives are what they were before it existed, and so is recording.json.
    left_out = {"workers"} | {k for k, drives in (("excitation", excited_drives), ("limit_drives", limit_drives)) if not drives}
    if tuple(config.ins_lever_arm) == (0.0, 0.0):  # no arm: nothing to declare
        left_out.add("lever_arm_declared")
    return {
        # `workers` is left out: it changes how fast, never what is written.
        "config": {
            k: v
            for k, v in asdict(config).items()
            if k not in left_out and not (config.recording == "clean" and k in ("recording", *PRODUCTION_ONLY))
        },
        "vehicle": asdict(params),
        "dbc": dbc.name,
        "profile": profile.name,
        "format": config.format,
        "seed": config.seed,
        "episodes": entries,
        **({"excited_drives": excited_drives} if excited_drives else {}),  # steering excitation (pipeline/synth/simulate.py)
        **({"limit_drives": limit_drives} if limit_drives else {}),  # driven near the limits (the same)
        "total_km": round(sum(e["km"] for e in entries), 3),
        "total_duration_s": round(sum(e["duration_s"] for e in entries), 3),
        "frames": totals,
    }
