"""The closed loop: the plant driven by a controller along a reference, the tracking errors, Table IX's rows."""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from ddk.normalise import Normalisation
from ddk.predictor import LatentLinearModel
from pipeline.artifacts import tracking
from pipeline.channels import DT
from pipeline.episodes.envelope import Box
from pipeline.track.car import TrackedCar, suv_car
from pipeline.track.controllers import CONTROLLERS, OUTPUTS, Built, Controller, Setup, TrackConfig, ddk_controller
from pipeline.track.envelope import reference_envelope
from pipeline.track.noise import noise_floor
from pipeline.track.references import Reference
from pipeline.track.smoothness import smoothness
from pipeline.workers import process_pool


@dataclass
class Trace:
    states: np.ndarray  # (T, 6): s_0 .. s_{T-1}, s_0 = the reference's first state
    controls: np.ndarray  # (T - 1, 2)
    step_time_s: np.ndarray  # (T - 1,) controller wall time (frame change, encoding / linearisation, QP)
    fallbacks: dict = field(default_factory=dict)
    solve_time_s: np.ndarray | None = None  # (T - 1,) QP update + solve only (MPCs)


def run_closed_loop(plant: Any, controller: Controller, reference: Reference, horizon: int, fallbacks: Callable[[], dict] | None = None) -> Trace:
    ref = reference.states
    T = len(ref)
    # The car starts as the reference's drive was at its first state, steering wheel and pedal included: a window
    # that opens in a bend (test_ep26_638: 0.35 rad/s, wheel at 2.5 rad) started with straight wheels and u_prev = 0
    # set the max vy, yaw-rate and vx errors of the run in its first 0.1-1 s (docs/2026-12-24-tracking-cells.md).
    u_prev = reference.controls[0].astype(np.float64) if len(reference.controls) else np.zeros(2)
    s = plant.reset(*ref[0], steer_wheel=float(u_prev[0]), pedal=float(u_prev[1]))
    states, controls, times, solves = [s], [], [], []
    # past the end: the reference's preview, then (if that is short) its last point held
    pad = np.vstack([ref, reference.preview, np.repeat(ref[-1:], horizon, axis=0)])
    for k in range(T - 1):
        t0 = time.perf_counter()
        u, t_qp = controller(s, pad[k + 1 : k + 1 + horizon], u_prev)
        times.append(time.perf_counter() - t0)
        u = np.asarray(u, dtype=np.float64)
        solves.append(t_qp)
        s = plant.step(float(u[0]), float(u[1]), DT)
        if not np.all(np.isfinite(s)):
            break
        states.append(s)
        controls.append(u)
        u_prev = u
    solve_s = np.array(solves[: len(controls)])
    return Trace(
        np.array(states),
        np.array(controls),
        np.array(times[: len(controls)]),
        fallbacks() if fallbacks else {},
        solve_s if np.all(np.isfinite(solve_s)) and len(solve_s) else None,
    )


def lateral_errors(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point (N, 2) to the polyline `path` (M, 2)."""
    a, b = path[:-1], path[1:]
    ab = b - a
    L2 = np.maximum((ab**2).sum(1), 1e-12)
    out = np.empty(len(points))
    for i in range(0, len(points), 256):  # chunks keep the (N, M) temporaries small
        p = points[i : i + 256, None, :]
        t = np.clip(((p - a) * ab).sum(-1) / L2, 0.0, 1.0)
        d = np.hypot(*np.moveaxis(a + t[..., None] * ab - p, -1, 0))
        out[i : i + 256] = d.min(1)
    return out


def tracking_metrics(trace: Trace, reference: Reference) -> tuple[dict, dict[str, np.ndarray]]:
    """(metrics, per-step error series) of one run."""
    ref = reference.states[: len(trace.states)]
    s = trace.states
    yaw_err = np.angle(np.exp(1j * (s[:, 2] - ref[:, 2])))
    errors = {
        "p2p": np.hypot(s[:, 0] - ref[:, 0], s[:, 1] - ref[:, 1]),
        "lateral": lateral_errors(s[:, :2], reference.states[:, :2]),
        "yaw": np.abs(yaw_err),
        "vx": np.abs(s[:, 3] - ref[:, 3]),
        "vy": np.abs(s[:, 4] - ref[:, 4]),
        "yaw_rate": np.abs(s[:, 5] - ref[:, 5]),
    }

    def stats(t: np.ndarray | None) -> dict:
        if t is None or not len(t):
            return {}
        t = t * 1e3
        return {"median": float(np.median(t)), "p99": float(np.percentile(t, 99)), "max": float(t.max())}

    return {
        "mean": {k: float(v.mean()) for k, v in errors.items()},
        "max": {k: float(v.max()) for k, v in errors.items()},
        "step_ms": stats(trace.step_time_s),  # the whole controller call
        "solve_ms": stats(trace.solve_time_s),  # QP update + solve only (MPCs)
        "smoothness": smoothness(trace.controls, DT),  # steering and pedal: rate RMS, share of power above 2 Hz
        "steps": int(len(trace.controls)),
        "completed": bool(len(trace.states) == len(reference.states)),
        "fallbacks": {str(k): int(v) for k, v in trace.fallbacks.items()},
    }, errors


def run_track(
    references: list[Reference],
    cfg: TrackConfig,
    model: LatentLinearModel | None = None,
    normalisation: Normalisation | None = None,
    car: TrackedCar | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    readout_data: list[tuple[np.ndarray, np.ndarray]] | None = None,
    envelope: Box | None = None,
    train_segments: list[tuple[np.ndarray, np.ndarray]] | None = None,
    ltv_normalisation: Normalisation | None = None,
) -> tuple[dict, dict]:
    """Every controller x horizon x reference. Returns (metrics, traces): metrics as metrics.json holds them
    (`pipeline.artifacts.tracking.Tracking`: runs keyed [controller][Np|Nc][reference], Table IX, read-out fits),
    traces keyed [controller][Np|Nc][reference].

    progress(done, total, what) is called before each closed-loop run (done runs so far, of total); with
    cfg.workers > 1 (the runs spread over processes, `_run_jobs`) as each run finishes, with that run.

    With compare_outputs, "ddk" (output = cfg.output) is followed by "ddk_latent_pose" (pose kinematic with
    output least_squares or linearised: the same read-out, the pose read from z) and "ddk_<output>" for each
    other output (with cfg.pose).
    readout_data: training (states, controls) segments, physical, for the least-squares read-out.
    envelope: the training data's envelope (pipeline.track.envelope.training_box): each reference is placed in it.
    train_segments: the training (states, controls) segments LTV-MPC's pose scale is fitted on where DDK's model has
    one (`Setup.ltv_pose_scale`); metrics.json then lists both under `pose_scale`.
    normalisation: DDK-MPC's units (the model's own); ltv_normalisation: LTV-MPC's where they differ (`Setup`).
    """
    setup = Setup(cfg, car or suv_car(cfg.dt_sim), normalisation, model, readout_data, train_segments, ltv_normalisation)
    metrics: dict = {}
    traces: dict = {}
    runs: list[tuple[str, Callable]] = []
    for name in cfg.controllers:
        build, uses_horizon = CONTROLLERS[name]
        runs.append((name, build))
        if name == "ddk" and cfg.compare_outputs:
            if cfg.output in ("least_squares", "linearised") and cfg.pose == "kinematic":
                runs.append(("ddk_latent_pose", lambda st, h, r: ddk_controller(st, h, r, cfg.output, "latent")))
            for other in (o for o in OUTPUTS if o != cfg.output):
                runs.append((f"ddk_{other}", lambda st, h, r, o=other: ddk_controller(st, h, r, o)))
    # Every controller is built here, in the order the runs are listed, before any run: a setting that cannot
    # build fails before minutes of runs, and the read-outs are fitted once, here (Setup caches them), whichever
    # process then drives the run.
    jobs: list[_Job] = []
    for name, build in runs:
        uses_horizon = name not in CONTROLLERS or CONTROLLERS[name][1]
        for horizon in cfg.horizons if uses_horizon else (1,):
            key_h = f"{horizon}|{horizon}" if uses_horizon else "-"
            jobs += [_Job(name, build(setup, horizon, ref), horizon, key_h, ref) for ref in references]
    for job, (m, trace, errs) in zip(jobs, _run_jobs(setup, jobs, cfg.workers, progress), strict=True):
        metrics.setdefault(job.name, {}).setdefault(job.key_h, {})[job.reference.name] = m
        traces.setdefault(job.name, {}).setdefault(job.key_h, {})[job.reference.name] = (trace, errs)
    readout = setup.fitted_readouts()
    # what no controller can track: the references' own noise (of the logged states, where the stage smoothed them
    # away: what it took away); none stored when a reference is too short to tell it
    floors = {r.name: noise_floor(r.states if r.logged is None else r.logged, DT) for r in references}
    noise = {k: f for k, f in floors.items() if f is not None} if all(f is not None for f in floors.values()) else None
    smoothed = cfg.reference_smoothing_s if any(r.logged is not None for r in references) else 0.0
    placed = reference_envelope(envelope, references) if envelope is not None else None
    out = tracking.tracking_dict([r.name for r in references], metrics, readout, setup.car.describe(), noise, smoothed, placed)
    if model is not None and model.pose_scale is not None:  # the kinematic poses' velocity scales (train.pose_scale)
        out["pose_scale"] = {"ddk": [float(v) for v in model.pose_scale]}
        if "ltv" in cfg.controllers:  # None: the segments could not tell it
            ltv = setup.ltv_pose_scale
            out["pose_scale"]["ltv"] = None if ltv is None else [float(v) for v in ltv]
    return out, traces


@dataclass(frozen=True)
class _Job:
    """One closed-loop run: a controller at one horizon on one reference."""

    name: str
    built: Built  # the controller, fresh (never stepped), and its fallback counts
    horizon: int
    key_h: str
    reference: Reference

    @property
    def what(self) -> str:
        return f"{self.name} {self.key_h} {self.reference.name}"


def _run_job(setup: Setup, job: _Job) -> tuple[dict, Trace, dict[str, np.ndarray]]:
    ctl, fallbacks = job.built
    trace = run_closed_loop(setup.car.make_plant(), ctl, job.reference, job.horizon, fallbacks)
    m, errs = tracking_metrics(trace, job.reference)
    return m, trace, errs


# What a worker runs on: set before the pool forks its workers (fork: they inherit it, whatever the platform's
# default). The controllers are closures over solvers and a torch module: none is pickled, only a job's index goes out.
_FORKED: tuple[Setup, list[_Job]] | None = None


@contextmanager
def one_thread() -> Iterator[None]:
    """BLAS and torch on one thread inside, restored after: a control step's matrices are small (tens to a few
    hundred rows), and OpenBLAS's threads cost more than they share there (DDK-MPC's step at N = 40: 16 ms on two
    threads against 1.05 ms on one, on this 2-core machine, `benchmarks/mpc.py`). Two workers on two cores with two
    threads each would also fight for them."""
    torch = sys.modules.get("torch")  # loaded with a DDK model; a run without one has no torch to limit
    before = torch.get_num_threads() if torch is not None else None
    with threadpool_limits(1):
        if torch is not None:
            torch.set_num_threads(1)
        try:
            yield
        finally:
            if torch is not None and before is not None:
                torch.set_num_threads(before)


def _run_forked(index: int) -> tuple[dict, Trace, dict[str, np.ndarray]]:
    assert _FORKED is not None
    setup, jobs = _FORKED
    with one_thread():
        return _run_job(setup, jobs[index])


def _run_jobs(
    setup: Setup, jobs: list[_Job], workers: int, progress: Callable[[int, int, str], None] | None
) -> list[tuple[dict, Trace, dict[str, np.ndarray]]]:
    """Every job's (metrics, trace, errors), in the jobs' order. Each run drives its own controller and a plant
    of its own, so the process it runs in changes its timings, not its trajectory."""
    workers = min(workers, len(jobs), os.cpu_count() or 1)
    if workers <= 1:
        results = []
        with one_thread():  # as each worker runs (below)
            for done, job in enumerate(jobs):
                if progress:
                    progress(done, len(jobs), job.what)
                results.append(_run_job(setup, job))
        return results
    global _FORKED
    _FORKED = (setup, jobs)
    out: dict[int, tuple[dict, Trace, dict[str, np.ndarray]]] = {}
    try:
        with process_pool(workers, multiprocessing.get_context("fork")) as pool:
            futures = {pool.submit(_run_forked, i): i for i in range(len(jobs))}
            if progress:
                progress(0, len(jobs), jobs[0].what)
            for future in as_completed(futures):
                out[futures[future]] = future.result()
                if progress:  # as runs finish: the last one finished stands for what is running
                    progress(len(out), len(jobs), jobs[futures[future]].what)
    finally:
        _FORKED = None
    return [out[i] for i in range(len(jobs))]
