"""The report's sections on the other stages: provenance, ingest quality, CAN replay, closed-loop tracking."""

from __future__ import annotations

import hashlib
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.channels import STATE
from pipeline.report.markdown import (
    channel_header,
    esc,
    fmt,
    fmt_count,
    horizon_label,
    mapping_table,
    markdown_table,
    num,
    rmse_of,
    short_horizon,
    sorted_horizons,
)

TRACK_COLUMNS = ("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate")
TRACK_HEADERS = ("P2P [m]", "Lat [m]", "ψ [rad]", "v<sub>x</sub> [m/s]", "v<sub>y</sub> [m/s]", "ψ̇ [rad/s]")
CONTROLLER_NAMES = {"ddk": "DDK-MPC", "ltv": "LTV-MPC", "pure_pursuit": "pure pursuit"}


# ---------------------------------------------------------------- provenance


def provenance(params_path: Path) -> dict[str, str]:
    """Git revision of the checkout holding params.yaml, and the params file's hash."""
    where = Path(params_path).resolve().parent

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
        "params.yaml sha256": hashlib.sha256(Path(params_path).read_bytes()).hexdigest()[:16],
    }


# ---------------------------------------------------------------- ingest quality


def nonzero(d: Any) -> dict[str, int]:
    return {str(k): int(v) for k, v in d.items() if num(v)} if isinstance(d, Mapping) else {}


REASON_NOTES = {"unknown_id": " (CAN ids not in the DBC)"}


def reasons(d: Mapping[str, int], notes: Mapping[str, str] | None = None) -> str:
    notes = notes or {}
    return ", ".join(f"{k.replace('_', ' ')} {fmt_count(v)}{notes.get(k, '')}" for k, v in d.items()) or "none"


def _coverage(cov: Any) -> str:
    """'100 % on every channel', or the channels below 100 % grouped by their (rounded) coverage."""
    if not isinstance(cov, Mapping) or not cov:
        return "n/a"
    low: dict[str, list[str]] = {}
    for k, v in cov.items():
        if num(v) is not None and float(v) < 1.0:
            low.setdefault(f"{100 * float(v):.2f} %", []).append(str(k))
    if not low:
        return "100 % on every channel"
    parts = [f"{pct} on {', '.join(chs)}" for pct, chs in sorted(low.items(), key=lambda x: float(x[0][:-2]))]
    return "; ".join(parts) + ("; 100 % on the others" if sum(map(len, low.values())) < len(cov) else "")


# Frames of CAN ids the DBC does not describe are counted as rejected by ingest, but
# they are other ECUs' traffic, not lost data: a log is clean despite them.
IGNORED_REASONS = ("unknown_id",)


def _log_issues(rec: Mapping) -> list[str]:
    issues = []
    rej = {k: v for k, v in nonzero(rec.get("rejected")).items() if k not in IGNORED_REASONS}
    if rej:
        issues.append("rejected " + reasons(rej))
    for key, what in (("gaps", "gaps"), ("lines_skipped", "lines skipped")):
        if num(rec.get(key)):
            issues.append(f"{fmt_count(rec[key])} {what}")
    if nonzero(rec.get("bad_values")):
        issues.append("bad values " + reasons(nonzero(rec["bad_values"])))
    if rec.get("truncated"):
        issues.append("truncated")
    if rec.get("error"):
        issues.append(f"failed: {rec['error']}")
    return issues


def ingest_section(rep: Any) -> str:
    """Totals, rejected by reason, gaps, segments, coverage; per-log rows only for logs with problems."""
    if not isinstance(rep, Mapping):
        return "The ingest report is not a mapping.\n"
    total = rep.get("total") if isinstance(rep.get("total"), Mapping) else {}
    logs = rep.get("logs")
    if isinstance(logs, Mapping):
        recs = [(str(k), v) for k, v in logs.items() if isinstance(v, Mapping)]
    elif isinstance(logs, list):
        recs = [(Path(str(v.get("log", i))).name, v) for i, v in enumerate(logs) if isinstance(v, Mapping)]
    else:
        recs = []
    parts = []
    if total:
        n_logs = total.get("logs", len(recs) or None)
        rows = [["logs", f"{fmt_count(n_logs)}" + (f" ({fmt_count(total['logs_failed'])} failed)" if num(total.get("logs_failed")) else "")]]
        for key, what in (("frames_read", "frames read"), ("frames_decoded", "frames decoded"), ("decoded", "frames decoded")):
            if key in total:
                rows.append([what, fmt_count(total[key])])
        rej = nonzero(total.get("rejected"))
        rows.append(["rejected", reasons(rej, REASON_NOTES)])
        for key, what in (("lines_skipped", "lines skipped"), ("truncated_logs", "truncated logs")):
            if num(total.get(key)):  # only when it happened
                rows.append([what, fmt_count(total[key])])
        for key, what in (("gaps", "gaps"), ("segments", "segments"), ("rows", "grid rows")):
            if key in total:
                rows.append([what, fmt_count(total[key])])
        if "coverage" in total:
            rows.append(["coverage", _coverage(total["coverage"])])
        parts.append(markdown_table(["item", "value"], rows))
    if recs:
        bad = [(name, r, _log_issues(r)) for name, r in recs]
        bad = [b for b in bad if b[2]]
        if not bad:
            unknown = sorted({int(nonzero(r.get("rejected")).get("unknown_id", 0)) for _, r in recs})
            extra = ""
            if unknown and unknown != [0]:
                span = fmt_count(unknown[0]) if len(unknown) == 1 else f"{fmt_count(unknown[0])}–{fmt_count(unknown[-1])}"
                extra = f" (besides {span} frames per log of CAN ids not in the DBC)"
            parts.append(f"All {len(recs)} logs were clean: no gaps, nothing rejected{extra}.\n")
        else:
            parts.append(f"{len(bad)} of {len(recs)} logs had problems (the others were clean):\n")
            parts.append(
                markdown_table(
                    ["log", "frames read", "segments", "coverage", "problems"],
                    [
                        [
                            esc(n),
                            fmt_count(r.get("frames_read")) if "frames_read" in r else "n/a",
                            fmt_count(r.get("segments")) if "segments" in r else "n/a",
                            esc(_coverage(r.get("coverage"))),
                            esc("; ".join(i)),
                        ]
                        for n, r, i in bad
                    ],
                )
            )
    if not parts:
        parts.append(mapping_table(rep))
    return "\n".join(parts)


# ---------------------------------------------------------------- replay (streaming against batch)


def replay_section(summary: Any, batch: Mapping[str, Mapping], batch_windows: Any = None) -> str:
    """Streaming next to batch RMSE, timing percentiles, frames rejected/dropped by reason.

    Tolerant of a summary missing parts: each table is skipped when its data is absent.
    """
    if not isinstance(summary, Mapping):
        return "The replay summary is not a JSON object.\n"
    parts = []
    st = summary.get("settings") if isinstance(summary.get("settings"), Mapping) else {}
    logs = summary.get("logs") if isinstance(summary.get("logs"), list) else []
    speed = num(st.get("speed", (summary.get("timing") or {}).get("speed") if isinstance(summary.get("timing"), Mapping) else None))
    pace = "as fast as possible" if speed == 0 else (f"at {speed:g}× real time" if speed is not None else "")
    where = f"onto a python-can `{st['interface']}` bus" if st.get("interface") else "onto a CAN bus"
    split = f" of the {st['split']} split" if st.get("split") else ""
    head = f"{len(logs) if logs else 'The'} log{'s' if len(logs) != 1 else ''}{split} replayed {where} {pace}".strip()
    if st.get("clock"):
        head += f" (timestamps: {st['clock']} clock)"
    parts.append(
        head
        + "; the stream is decoded, resampled and scored frame by frame."
        + (" **The replay was interrupted: partial results.**" if summary.get("interrupted") else "")
        + "\n"
    )

    metrics = summary.get("metrics") if isinstance(summary.get("metrics"), Mapping) else {}
    win = summary.get("windows") if isinstance(summary.get("windows"), Mapping) else {}
    if metrics:
        rows, worst = [], (0.0, None)
        for name, by_h in metrics.items():
            if not isinstance(by_h, Mapping):
                continue
            for h in sorted_horizons(by_h):
                s = [rmse_of(metrics, name, h, ch) for ch in STATE]
                b = [rmse_of(batch, name, h, ch) for ch in STATE]
                diffs = [abs(x - y) for x, y in zip(s, b) if x is not None and y is not None]
                d = max(diffs) if diffs else None
                if d is not None and d >= worst[0]:
                    worst = (d, (name, h))
                rows.append([esc(name), horizon_label(h), "stream", *(fmt(v) for v in s), fmt(d) if d is not None else "n/a"])
                rows.append(["", "", "batch", *(fmt(v) for v in b), ""])
        n_stream = win.get("scored")
        note = f"{fmt_count(n_stream)} windows scored on the stream" if n_stream is not None else "streaming windows"
        if batch_windows is not None:
            note += f", {fmt_count(batch_windows)} in the batch evaluation"
            if n_stream is not None and n_stream != batch_windows:
                note += " (**different window sets**: the stream replays only some logs, so the RMSE differ)"
        agree = (
            f"Largest |stream − batch| RMSE difference: {worst[0]:.3g} ({worst[1][0]}, {short_horizon(worst[1][1])})"
            if worst[1] is not None
            else "No model is in both the stream and the batch metrics"
        )
        parts.append(f"RMSE per horizon, streaming against batch ({note}). {agree}.\n")
        parts.append(markdown_table(["model", "steps (20 ms)", "source", *(channel_header(ch) for ch in STATE), "max \\|Δ\\|"], rows))

    timing = summary.get("timing") if isinstance(summary.get("timing"), Mapping) else {}
    trows = []
    for key, what in (("step_time_ms", "processing time per 20 ms step [ms]"),):
        v = timing.get(key)
        if isinstance(v, Mapping):
            trows.append([what, *(fmt(num(v.get(p))) for p in ("p50", "p99", "max", "mean"))])
    lat = summary.get("latency_ms")
    if isinstance(lat, Mapping):
        trows.append(["latency per 20 ms step [ms]", *(fmt(num(lat.get(p))) for p in ("p50", "p99", "max", "mean"))])
    if trows:
        extra = []
        if num(timing.get("frames_per_s")) is not None:
            extra.append(f"{fmt_count(int(round(timing['frames_per_s'])))} frames/s")
        if num(timing.get("realtime_factor")) is not None:
            extra.append(f"{timing['realtime_factor']:.3g}× real time")
        if lat is None:
            extra.append("latency not measured: frames queue when replaying as fast as possible, so only processing time is meaningful")
        elif isinstance(lat, Mapping) and num(lat.get("merged_chunks")):
            extra.append(f"**the receiver fell behind in {fmt_count(lat['merged_chunks'])} chunks**")
        parts.append("Timing" + (f" ({'; '.join(extra)})" if extra else "") + ":\n")
        parts.append(markdown_table(["", "p50", "p99", "max", "mean"], trows))

    frames = summary.get("frames") if isinstance(summary.get("frames"), Mapping) else {}
    if frames:
        frows = [
            [what, fmt_count(frames[k])]
            for k, what in (("read", "read from the logs"), ("sent", "sent"), ("received", "received"), ("decoded", "decoded"))
            if k in frames
        ]
        rej = nonzero(frames.get("rejected"))
        frows.append(["rejected", reasons(rej)])
        frows.append(["dropped", reasons(nonzero(frames.get("dropped")))])
        for k, what in (
            ("insufficient_history", "windows skipped: insufficient history"),
            ("not_contiguous", "windows skipped: not contiguous on the stream"),
            ("incomplete", "windows incomplete at the end"),
        ):
            if num(win.get(k)):
                frows.append([what, fmt_count(win[k])])
        parts.append("Frames:\n")
        parts.append(markdown_table(["", "count"], frows))
    return "\n".join(parts)


# ---------------------------------------------------------------- closed-loop tracking


def _aggregate(runs: list[Mapping]) -> dict:
    """One Table IX row from a controller's runs (as pipeline.track.aggregate_rows): the mean of the runs'
    means and the max of their maxes; times the median of the medians, the max of the p99 and max."""
    row: dict = {
        "references": len(runs),
        "completed": sum(1 for r in runs if r.get("completed", True)),
        "fallbacks": sum(int(v) for r in runs for v in (r.get("fallbacks") or {}).values() if num(v) is not None),
    }
    for stat, fn in (("mean", np.mean), ("max", np.max)):
        row[stat] = {}
        for c in TRACK_COLUMNS:
            xs = [num((r.get(stat) or {}).get(c)) for r in runs]
            row[stat][c] = float(fn(xs)) if xs and all(x is not None for x in xs) else None
    for key in ("solve_ms", "step_ms"):
        if runs and all(isinstance(r.get(key), Mapping) and r[key] for r in runs):
            row[key] = {k: float(fn([r[key].get(k, np.nan) for r in runs])) for k, fn in (("median", np.median), ("p99", np.max), ("max", np.max))}
    return row


def track_rows(metrics: Mapping) -> list[dict]:
    """Table IX rows: the track stage's `aggregate` list when present, else computed from the runs
    (controller -> Np|Nc -> reference -> metrics; non-mapping entries such as `aggregate` are not runs)."""
    agg = metrics.get("aggregate")
    if isinstance(agg, list) and agg and all(isinstance(r, Mapping) and "controller" in r for r in agg):
        return [dict(r) for r in agg]
    out = []
    for name, by_h in metrics.items():
        if not isinstance(by_h, Mapping):
            continue
        for h, by_ref in by_h.items():
            runs = [r for r in by_ref.values() if isinstance(r, Mapping)] if isinstance(by_ref, Mapping) else []
            if runs:
                out.append({"controller": name, "horizon": str(h), **_aggregate(runs)})
    return out


def controller_name(name: str) -> str:
    if name in CONTROLLER_NAMES:
        return CONTROLLER_NAMES[name]
    if name.startswith("ddk_"):  # the DDK-MPC with another output read-out (track.compare_outputs)
        return f"DDK-MPC ({name[4:].replace('_', ' ')})"
    return name


def _times(t: Any) -> str:
    if not isinstance(t, Mapping) or not t:
        return "–"
    return " / ".join(f"{v:.2f}" if (v := num(t.get(k))) is not None else "n/a" for k in ("median", "p99", "max"))


def track_section(metrics: Any) -> str:
    """The paper's Table IX: mean and max rows per controller and Np|Nc, lowest error per column in bold."""
    if not isinstance(metrics, Mapping):
        return "The tracking metrics are not a JSON object.\n"
    rows = track_rows(metrics)
    if not rows:
        return "The tracking metrics hold no runs.\n"
    refs = sorted(
        {ref for by_h in metrics.values() if isinstance(by_h, Mapping) for by_ref in by_h.values() if isinstance(by_ref, Mapping) for ref in by_ref}
    )
    table = []
    for stat in ("mean", "max"):
        vals = [[num((r.get(stat) or {}).get(c)) for c in TRACK_COLUMNS] for r in rows]
        best = [min((v for v in col if v is not None), default=None) for col in zip(*vals)]
        for r, vs in zip(rows, vals):
            cells = [
                f"**{v:.3f}**" if v is not None and v == b and len(rows) > 1 else (f"{v:.3f}" if v is not None else "n/a") for v, b in zip(vs, best)
            ]
            done, n = r.get("completed"), r.get("references")
            completed = f"{done}/{n}" if done == n else f"**{done}/{n}**"
            table.append(
                [
                    stat,
                    esc(controller_name(str(r.get("controller")))),
                    esc(r.get("horizon", "")),
                    *cells,
                    _times(r.get("solve_ms")),
                    _times(r.get("step_ms")),
                    fmt_count(r.get("fallbacks", 0)),
                    completed,
                ]
            )
    failed = [f"{controller_name(str(r['controller']))} {r.get('horizon')}" for r in rows if r.get("completed") != r.get("references")]
    text = (
        f"Closed-loop P2P tracking on the synthetic SUV plant, {len(refs)} reference{'s' if len(refs) != 1 else ''} "
        f"({', '.join(refs)}). Errors are absolute: per run the mean and max over its steps, then the mean of the "
        "means and the max of the maxes over the references. T<sub>s</sub>: the MPC's QP update and solve per 20 ms "
        "step, and the whole controller call (median of the runs' medians, max of their p99 and max). "
        "Lowest error per column in bold."
    )
    if failed:
        text += f" **Did not complete every reference: {', '.join(failed)}.**"
    headers = [
        "stat",
        "controller",
        "N<sub>p</sub>\\|N<sub>c</sub>",
        *TRACK_HEADERS,
        "T<sub>s</sub> QP median / p99 / max [ms]",
        "step median / p99 / max [ms]",
        "fallbacks",
        "completed",
    ]
    return text + "\n\n" + markdown_table(headers, table)
