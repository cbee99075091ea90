"""The report's sections on the other stages: provenance, ingest quality, CAN replay, closed-loop tracking.

Each reads a typed result of the artifacts layer (validated where it was read), so
no section guesses keys; Table IX is rendered here once, for the report and for
the track stage's own report.md.
"""

from __future__ import annotations

import hashlib
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path

from pipeline.artifacts.ingested import IngestReport, LogRecord
from pipeline.artifacts.replay import ReplayResult
from pipeline.artifacts.results import Metrics, rmse
from pipeline.artifacts.tracking import COLUMNS, SMOOTHNESS, TableRow, TimeStats, Tracking
from pipeline.channels import STATE
from pipeline.report.envelope import NAMES
from pipeline.report.markdown import channel_header, esc, fmt, fmt_count, horizon_label, markdown_table, short_horizon, sorted_horizons

TRACK_HEADERS = ("P2P [m]", "Lat [m]", "ψ [rad]", "v<sub>x</sub> [m/s]", "v<sub>y</sub> [m/s]", "ψ̇ [rad/s]")
# SMOOTHNESS's columns: each control's rate RMS and its share of power above 2 Hz (pipeline.track.smoothness)
SMOOTHNESS_HEADERS = ("δ̇ RMS [rad/s]", "δ >2 Hz", "pedal rate RMS [1/s]", "pedal >2 Hz")
CONTROLLER_NAMES = {"ddk": "DDK-MPC", "ltv": "LTV-MPC", "pure_pursuit": "pure pursuit"}


# ---------------------------------------------------------------- provenance


def provenance(params_path: Path | None) -> dict[str, str]:
    """Git revision of the checkout holding params.yaml, and the params file's hash (None: the built-in defaults, no file)."""
    where = Path(params_path).resolve().parent if params_path is not None else Path.cwd()

    def git(*args: str) -> str | None:
        try:
            r = subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    rev = git("rev-parse", "HEAD")
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return {
        "git revision": (rev + (" (uncommitted changes)" if dirty else "")) if rev else "unknown (no git commit)",
        "params.yaml sha256": hashlib.sha256(Path(params_path).read_bytes()).hexdigest()[:16]
        if params_path is not None
        else "none (the built-in defaults)",
    }


# ---------------------------------------------------------------- ingest quality


def nonzero(d: Mapping[str, int]) -> dict[str, int]:
    return {str(k): int(v) for k, v in d.items() if v}


REASON_NOTES = {"unknown_id": " (CAN ids not in the DBC)"}


def reasons(d: Mapping[str, int], notes: Mapping[str, str] | None = None) -> str:
    notes = notes or {}
    return ", ".join(f"{k.replace('_', ' ')} {fmt_count(v)}{notes.get(k, '')}" for k, v in d.items()) or "none"


def coverage_text(cov: Mapping[str, float]) -> str:
    """'100 % on every channel', or the channels below 100 % grouped by their (rounded) coverage."""
    if not cov:
        return "n/a"
    low: dict[str, list[str]] = {}
    for k, v in cov.items():
        if v < 1.0:
            low.setdefault(f"{100 * v:.2f} %", []).append(str(k))
    if not low:
        return "100 % on every channel"
    parts = [f"{pct} on {', '.join(chs)}" for pct, chs in sorted(low.items(), key=lambda x: float(x[0][:-2]))]
    return "; ".join(parts) + ("; 100 % on the others" if sum(map(len, low.values())) < len(cov) else "")


# Frames of CAN ids the DBC does not describe are counted as rejected by ingest, but
# they are other ECUs' traffic, not lost data: a log is clean despite them.
IGNORED_REASONS = ("unknown_id",)


def log_issues(rec: LogRecord) -> list[str]:
    issues = []
    rej = {k: v for k, v in nonzero(rec.rejected).items() if k not in IGNORED_REASONS}
    if rej:
        issues.append("rejected " + reasons(rej))
    for value, what in ((rec.gaps, "gaps"), (rec.lines_skipped, "lines skipped")):
        if value:
            issues.append(f"{fmt_count(value)} {what}")
    if nonzero(rec.bad_values):
        issues.append("bad values " + reasons(nonzero(rec.bad_values)))
    if rec.truncated:
        issues.append("truncated")
    if rec.error:
        issues.append(f"failed: {rec.error}")
    return issues


def ingest_section(rep: IngestReport) -> str:
    """Totals, rejected by reason, gaps, segments, coverage; per-log rows only for logs with problems."""
    total = rep.total
    recs = [(Path(r.log).name, r) for r in rep.logs]
    rows = [["logs", fmt_count(total.logs) + (f" ({fmt_count(total.logs_failed)} failed)" if total.logs_failed else "")]]
    rows.append(["frames read", fmt_count(total.frames_read)])
    rows.append(["frames decoded", fmt_count(total.frames_decoded)])
    rows.append(["rejected", reasons(nonzero(total.rejected), REASON_NOTES)])
    for value, what in ((total.lines_skipped, "lines skipped"), (total.truncated_logs, "truncated logs")):
        if value:  # only when it happened
            rows.append([what, fmt_count(value)])
    rows += [["gaps", fmt_count(total.gaps)], ["segments", fmt_count(total.segments)], ["grid rows", fmt_count(total.rows)]]
    rows.append(["coverage", coverage_text(total.coverage)])
    parts = [markdown_table(["item", "value"], rows)]
    bad = [(name, r, i) for name, r in recs if (i := log_issues(r))]
    if recs and not bad:
        unknown = sorted({int(r.rejected.get("unknown_id", 0)) for _, r in recs})
        extra = ""
        if unknown and unknown != [0]:
            span = fmt_count(unknown[0]) if len(unknown) == 1 else f"{fmt_count(unknown[0])}–{fmt_count(unknown[-1])}"
            extra = f" (besides {span} frames per log of CAN ids not in the DBC)"
        parts.append(f"All {len(recs)} logs were clean: no gaps, nothing rejected{extra}.\n")
    elif bad:
        parts.append(f"{len(bad)} of {len(recs)} logs had problems (the others were clean):\n")
        parts.append(
            markdown_table(
                ["log", "frames read", "segments", "coverage", "problems"],
                [[esc(n), fmt_count(r.frames_read), fmt_count(r.segments), esc(coverage_text(r.coverage)), esc("; ".join(i))] for n, r, i in bad],
            )
        )
    return "\n".join(parts)


# ---------------------------------------------------------------- replay (streaming against batch)


def replay_section(result: ReplayResult, batch: Metrics, batch_windows: int | None = None) -> str:
    """Streaming next to batch RMSE, timing percentiles, frames rejected/dropped by reason."""
    summary, metrics = result.summary, result.metrics
    st, win = summary.settings, summary.windows
    logs = summary.logs
    speed = st.speed
    pace = "as fast as possible" if speed == 0 else f"at {speed:g}× real time"
    where = f"onto a python-can `{st.interface}` bus"
    split = f" of the {st.split} split" if st.split else ""
    head = f"{len(logs) if logs else 'The'} log{'s' if len(logs) != 1 else ''}{split} replayed {where} {pace}".strip()
    head += f" (timestamps: {st.clock} clock)"
    parts = [
        head
        + "; the stream is decoded, resampled and scored frame by frame."
        + (" **The replay was interrupted: partial results.**" if summary.interrupted else "")
        + "\n"
    ]
    if metrics:
        rows: list[list[str]] = []
        worst: tuple[float, tuple[str, str] | None] = (0.0, None)
        for name, by_h in metrics.items():
            for h in sorted_horizons(by_h):
                s = [rmse(metrics, name, h, ch) for ch in STATE]
                b = [rmse(batch, name, h, ch) for ch in STATE]
                diffs = [abs(x - y) for x, y in zip(s, b) if x is not None and y is not None]
                d = max(diffs) if diffs else None
                if d is not None and d >= worst[0]:
                    worst = (d, (name, h))
                rows.append([esc(name), horizon_label(h), "stream", *(fmt(v) for v in s), fmt(d) if d is not None else "n/a"])
                rows.append(["", "", "batch", *(fmt(v) for v in b), ""])
        note = f"{fmt_count(win.scored)} windows scored on the stream"
        if batch_windows is not None:
            note += f", {fmt_count(batch_windows)} in the batch evaluation"
            if win.scored != batch_windows:
                note += " (**different window sets**: the stream replays only some logs, so the RMSE differ)"
        agree = (
            f"Largest |stream − batch| RMSE difference: {worst[0]:.3g} ({worst[1][0]}, {short_horizon(worst[1][1])})"
            if worst[1] is not None
            else "No model is in both the stream and the batch metrics"
        )
        parts.append(f"RMSE per horizon, streaming against batch ({note}). {agree}.\n")
        parts.append(markdown_table(["model", "steps (20 ms)", "source", *(channel_header(ch) for ch in STATE), "max \\|Δ\\|"], rows))

    timing, lat = summary.timing, summary.latency_ms
    percentiles = ("p50", "p99", "max", "mean")
    trows = [["processing time per 20 ms step [ms]", *(fmt(getattr(timing.step_time_ms, p)) for p in percentiles)]]
    if lat is not None:
        trows.append(["latency per 20 ms step [ms]", *(fmt(getattr(lat, p)) for p in percentiles)])
    extra = []
    if timing.frames_per_s is not None:
        extra.append(f"{fmt_count(int(round(timing.frames_per_s)))} frames/s")
    if timing.realtime_factor is not None:
        extra.append(f"{timing.realtime_factor:.3g}× real time")
    if lat is None:
        extra.append("latency not measured: frames queue when replaying as fast as possible, so only processing time is meaningful")
    elif lat.merged_chunks:
        extra.append(f"**the receiver fell behind in {fmt_count(lat.merged_chunks)} chunks**")
    parts.append("Timing" + (f" ({'; '.join(extra)})" if extra else "") + ":\n")
    parts.append(markdown_table(["", "p50", "p99", "max", "mean"], trows))

    frames = summary.frames
    frows = [
        [what, fmt_count(getattr(frames, k))]
        for k, what in (("read", "read from the logs"), ("sent", "sent"), ("received", "received"), ("decoded", "decoded"))
    ]
    frows.append(["rejected", reasons(nonzero(frames.rejected))])
    frows.append(["dropped", reasons(nonzero(frames.dropped))])
    for value, what in (
        (win.insufficient_history, "windows skipped: insufficient history"),
        (win.not_contiguous, "windows skipped: not contiguous on the stream"),
        (win.incomplete, "windows incomplete at the end"),
    ):
        if value:
            frows.append([what, fmt_count(value)])
    parts.append("Frames:\n")
    parts.append(markdown_table(["", "count"], frows))
    return "\n".join(parts)


# ---------------------------------------------------------------- closed-loop tracking (Table IX)


def controller_name(name: str) -> str:
    if name in CONTROLLER_NAMES:
        return CONTROLLER_NAMES[name]
    if name.startswith("ddk_"):  # the DDK-MPC with another output read-out (track.compare_outputs)
        return f"DDK-MPC ({name[4:].replace('_', ' ')})"
    return name


def _times(t: TimeStats | None) -> str:
    return "–" if t is None else f"{t.median:.2f} / {t.p99:.2f} / {t.max:.2f}"


def table_ix(rows: Sequence[TableRow]) -> str:
    """The paper's Table IX: mean and max rows per controller and Np|Nc, lowest error per column in bold."""
    table = []
    for stat in ("mean", "max"):
        vals = [[getattr(r, stat)[c] for c in COLUMNS] for r in rows]
        best = [min(col) for col in zip(*vals)] if vals else []
        for r, vs in zip(rows, vals):
            cells = [f"**{v:.3f}**" if v == b and len(rows) > 1 else f"{v:.3f}" for v, b in zip(vs, best)]
            smooth = r.smoothness.get(stat)
            smooth_cells = [f"{smooth[c]:.3f}" if smooth else "–" for c in SMOOTHNESS]
            completed = f"{r.completed}/{r.references}" if r.completed == r.references else f"**{r.completed}/{r.references}**"
            table.append(
                [
                    stat,
                    esc(controller_name(r.controller)),
                    esc(r.horizon),
                    *cells,
                    *smooth_cells,
                    _times(r.solve_ms),
                    _times(r.step_ms),
                    fmt_count(r.fallbacks),
                    completed,
                ]
            )
    headers = [
        "stat",
        "controller",
        "N<sub>p</sub>\\|N<sub>c</sub>",
        *TRACK_HEADERS,
        *SMOOTHNESS_HEADERS,
        "T<sub>s</sub> QP median / p99 / max [ms]",
        "step median / p99 / max [ms]",
        "fallbacks",
        "completed",
    ]
    return markdown_table(headers, table)


def track_section(tracking: Tracking) -> str:
    """Table IX with what it measures: the plant, the references, how the rows aggregate the runs."""
    rows = tracking.table_ix
    if not rows:
        return "The tracking metrics hold no runs.\n"
    refs = tracking.references
    failed = [f"{controller_name(r.controller)} {r.horizon}" for r in rows if r.completed != r.references]
    plant = tracking.plant or {}
    where = f"the {plant.get('name') or 'identified plant'}" if plant.get("kind") == "identified" else "the synthetic SUV plant"
    if plant.get("sensors"):  # pipeline.track.sensors: the controllers see the car as its recording logs it
        where += " seen through the recording's sensors (metrics.json plant.sensors), every error scored on what they measure"
    text = (
        f"Closed-loop P2P tracking on {where}, {len(refs)} reference{'s' if len(refs) != 1 else ''} "
        f"({', '.join(refs)}). Errors are absolute: per run the mean and max over its steps, then the mean of the "
        "means and the max of the maxes over the references. T<sub>s</sub>: the MPC's QP update and solve per 20 ms "
        "step, and the whole controller call (median of the runs' medians, max of their p99 and max). "
        "Lowest error per column in bold. Smoothness (δ: steering wheel; pedal: signed): per run the control's rate "
        "RMS and the share of its detrended power above 2 Hz (chatter), then their mean and max over the references."
    )
    if failed:
        text += f" **Did not complete every reference: {', '.join(failed)}.**"
    if tracking.pose_scale:  # train.pose_scale: the MPCs' kinematic poses integrate scaled velocities
        said = []
        for name, key in (("DDK-MPC", "ddk"), ("LTV-MPC", "ltv")):
            if key in tracking.pose_scale:  # LTV-MPC's is absent where it did not run
                v = tracking.pose_scale[key]
                said.append(
                    f"{name} s<sub>x</sub> {v[0]:.4f}, s<sub>y</sub> {v[1]:.4f}" if v else f"{name} none (the training segments could not tell it)"
                )
        text += f" The MPCs' poses integrate the body velocities times a fitted scale (train.pose_scale): {'; '.join(said)}."
    return text + "\n\n" + table_ix(rows) + noise_floor_section(tracking) + reference_envelope_section(tracking)


def reference_envelope_section(tracking: Tracking) -> str:
    """Each reference against the training envelope (pipeline.track.envelope): its share of steps outside the box
    and, per quantity it leaves, its range against the box; '' for metrics without it."""
    env = tracking.envelope
    if env is None or not env.references:
        return ""
    rows, outside = [], []
    for name in tracking.references:
        r = env.references.get(name)
        if r is None:
            continue
        left = [
            f"{NAMES.get(q, q)} {fmt(r.range[q][0])} … {fmt(r.range[q][1])} (box {fmt(env.box[q][0])} … {fmt(env.box[q][1])}): {share:.0%}"
            for q, share in r.share_by_quantity.items()
            if share > 0
        ]
        rows.append([esc(name), f"{r.share_outside:.1%}", "**outside**" if r.outside else "inside", "; ".join(left) or "-"])
        if r.outside:
            outside.append(name)
    text = (
        "\n\nThe references against the training envelope (the training split's 0.1th-99.9th percentile box of speed, yaw "
        "rate, centripetal acceleration, steering and the longitudinal command, as for the evaluation windows; a "
        f"reference lies outside when more than {env.max_outside_share:.0%} of its steps leave it, "
        "pipeline/track/envelope.py):\n\n"
        + markdown_table(["reference", "steps outside", "envelope", "what it leaves: its range (the box): share of steps"], rows)
    )
    if outside:
        text += (
            f"\n\n**{', '.join(outside)} {'asks' if len(outside) == 1 else 'ask'} the controllers for what the training data "
            "never held**: a learned model's errors there measure its extrapolation as much as its tracking.\n"
        )
    return text


def noise_floor_section(tracking: Tracking) -> str:
    """The references' own noise under each column (pipeline.track.noise): with the references smoothed
    (`reference_smoothing_s`), what the smoothing took away; without, what a car driving the true trajectory exactly
    would score against them; '' for metrics written before it."""
    floor = tracking.noise_floor
    if floor is None:
        return ""
    rows = [[esc(name), *(f"{floor.references[name][c]:.4f}" for c in COLUMNS)] for name in tracking.references if name in floor.references]
    how = "estimated from each reference alone: the residual of a 0.5 s cubic Savitzky-Golay fit, pipeline/track/noise.py; a reference driven on the plant has almost none"
    if tracking.reference_smoothing_s > 0:
        rows.append(["**mean**", *(f"**{floor.mean[c]:.4f}**" for c in COLUMNS)])
        text = (
            "\n\nThe test windows were smoothed before the controllers tracked them and were scored against them (a cubic Savitzky-Golay fit over "
            f"{tracking.reference_smoothing_s:g} s, track.reference_smoothing_s), as a planner hands a controller a trajectory without "
            "sensor noise. The log's own noise that this took away, per column: the floor it would put under the mean errors "
            f"had they been scored against the logged states ({how}):\n\n"
        )
    else:
        rows.append(["**mean** (Table IX's mean rows)", *(f"**{floor.mean[c]:.4f}**" for c in COLUMNS)])
        text = (
            "\n\nThe references' own measurement noise sets a floor under the mean errors: a car that drove the true trajectory "
            f"exactly would score this much against them ({how}).\n\n"
        )
    return text + markdown_table(["reference", *TRACK_HEADERS], rows)


def exports_section(model_dir: str = "models/ddk", input_lag_s: Sequence[float] = (), coordinates: str | None = None, members: int = 1) -> str:
    """The exports a user can make of this run's DDK (README "Use the model elsewhere"; ddk.export); for a model trained
    on the actuators' lag (`input_lag_s`) ONNX and the FMU, which carry the lag's state; for one in curvature
    coordinates (`coordinates`) or the mean of several trainings (`members` > 1) none, which the report says instead
    of the table."""
    if members > 1:
        return (
            "## Use the model elsewhere\n\n"
            f"This run's DDK is the mean of {members} trainings (train.members): the exports carry one trained network, and "
            "`ddk export` refuses the model; one trained with `train.members: 1` exports.\n"
        )
    if coordinates not in (None, "velocities"):
        return (
            "## Use the model elsewhere\n\n"
            f"This run's DDK is in {coordinates} coordinates (model.coordinates): the exports (ONNX, FMU, the C DDK-MPC) apply "
            "the normalisation's centre and scale alone, not the division by the speed, and `ddk export` refuses the model; "
            "one trained with `model.coordinates: velocities` exports.\n"
        )
    lagged = any(t > 0 for t in input_lag_s)
    rows = [
        ["ONNX one-step map", f"`ddk export onnx --model {model_dir} --out ddk.onnx`", "onnxruntime, any ONNX runtime; SI in and out"],
        ["FMU (FMI co-simulation, 20 ms)", f"`ddk export fmu --model {model_dir} --out ddk.fmu`", "Simulink, CarMaker, Dymola, OpenModelica, fmpy"],
        ["DDK-MPC QP for C", f"`ddk export mpc --model {model_dir} --episodes data/episodes --out ddk_mpc.bin`", "ddk/export/c/mpc_step.c with DAQP"],
    ]
    if lagged:
        rows = rows[:2]
    note = (
        f"\nThis run's DDK takes its commands through the actuators' lag (model.input_lag_s {list(input_lag_s)}): the ONNX graph "
        "and the FMU carry the lag's state; the C DDK-MPC does not yet, and `ddk export mpc` refuses it (a model "
        "trained with `model.input_lag_s: []` exports to all three).\n"
        if lagged
        else "\n(params.yaml `export.formats: [onnx, fmu]` makes `dvc repro` write the first two to results/export.)\n"
    )
    return "## Use the model elsewhere\n\n" + markdown_table(["export", "command", "runs in"], rows) + note
