"""The track stage's edges: its inputs read from the episodes folder, its outputs (metrics.json, report.md, plots)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ddk.normalise import Normalisation
from pipeline import plots
from pipeline.errors import InputError
from pipeline.track.controllers import TrackConfig
from pipeline.track.loop import COLUMNS, aggregate_rows
from pipeline.track.references import STATES, Reference, references_from_episodes


def summary_table(metrics: dict) -> str:
    """Markdown table as the paper's Table IX: mean and max over all references, per controller and horizon."""
    rows = metrics.get("aggregate") if isinstance(metrics.get("aggregate"), list) else aggregate_rows(metrics)
    lines = [
        "| stat | controller | Np|Nc | P2P (m) | Lat (m) | yaw (rad) | vx (m/s) | vy (m/s) | yaw rate (rad/s) "
        "| T_s QP median / p99 / max (ms) | step median / p99 / max (ms) | fallbacks | completed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    fmt = lambda t: " / ".join(f"{t[k]:.3f}" for k in ("median", "p99", "max")) if t else "-"  # noqa: E731
    for stat in ("mean", "max"):
        for r in rows:
            lines.append(
                f"| {stat} | {r['controller']} | {r['horizon']} | "
                + " | ".join(f"{r[stat][c]:.3f}" for c in COLUMNS)
                + f" | {fmt(r.get('solve_ms'))} | {fmt(r.get('step_ms'))} | {r['fallbacks']} | {r['completed']}/{r['references']} |"
            )
    return "\n".join(lines) + "\n"


def load_test_references(episodes_dir, cfg: TrackConfig) -> tuple[list[Reference], Normalisation]:
    """The test-split references and the episodes' normalisation (read at the stage's edge)."""
    d = Path(episodes_dir)
    test_path, norm_path = d / "test.parquet", d / "normalisation.json"
    if not norm_path.is_file():
        raise InputError(norm_path, "no normalisation.json in the episodes folder")
    try:
        norm = Normalisation.load(norm_path)
    except (ValueError, KeyError) as exc:
        raise InputError(norm_path, f"not a normalisation file ({exc})") from None
    refs: list[Reference] = []
    if cfg.references:
        if not test_path.is_file():
            raise InputError(test_path, "no test split in the episodes folder")
        refs = references_from_episodes(pd.read_parquet(test_path), cfg.references, cfg.reference_s, cfg.seed, preview_steps=max(cfg.horizons))
    return refs, norm


def load_training_segments(episodes_dir) -> list[tuple[np.ndarray, np.ndarray]]:
    """(states (T, 6), controls (T, 2)) physical, per contiguous segment of the training split."""
    path = Path(episodes_dir) / "train.parquet"
    if not path.is_file():
        raise InputError(path, "no training split in the episodes folder (the least-squares read-out is fitted on it)")
    df = pd.read_parquet(path)
    keys = [k for k in ("episode", "segment") if k in df.columns]
    missing = [c for c in (*STATES, "steer", "pedal") if c not in df.columns]
    if missing or not keys:
        raise InputError(path, f"training split lacks column(s) {missing or ['episode']}")
    return [(g[list(STATES)].to_numpy(np.float64), g[["steer", "pedal"]].to_numpy(np.float64)) for _, g in df.groupby(keys, sort=True)]


def _readout_section(metrics: dict) -> str:
    fits = metrics.get("readout")
    if not isinstance(fits, list) or not fits:
        return ""
    names = list(fits[0]["rmse_normalised"]["paper"])
    lines = [
        "\n## DDK-MPC output matrix: paper C = [I 0] vs least-squares read-out C_ls\n",
        "With the paper's block-diagonal A the first m latent entries evolve on their own (pairs (x, y), (yaw, vx), "
        "(vy, yaw rate)), so under the paper's C predicted position never integrates velocity (model.state_dynamics: "
        "coupled gives the state its own learned block and a coupling from the features). C_ls reads "
        "the state from every latent mode; it is fitted once per horizon on latents rolled out over "
        "training windows. RMSE (normalised units) of each read-out over those rolled-out windows:\n",
        "| N_p | read-out | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for f in fits:
        for k in ("paper", "least_squares"):
            lines.append(f"| {f['horizon']} | {k} | " + " | ".join(f"{f['rmse_normalised'][k][n]:.4f}" for n in names) + " |")
    return "\n".join(lines) + "\n"


def write_outputs(out: str | Path, metrics: dict, traces: dict, references: list[Reference]) -> list[str]:
    """metrics.json (controller -> Np|Nc -> reference -> metrics), report.md (Table IX), plots; returns file names."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    table = summary_table(metrics)
    (out / "report.md").write_text(
        f"# Closed-loop P2P tracking on the {(metrics.get('plant') or {}).get('name', 'synthetic SUV')}\n\n"
        f"References: {', '.join(r.name for r in references)}. Errors are absolute, "
        "mean and max over all references (mean of the runs' means, max of their maxes). T_s QP is the OSQP update + "
        "solve per 20 ms step (median of the runs' medians, max of their p99 / max); step is the whole controller "
        "call (frame change, encoding or linearisation and QP rebuild, solve). `ddk` is DDK-MPC with the configured "
        "output matrix, `ddk_<other>` the same controller with the other one (track.output, track.compare_outputs).\n\n"
        + table
        + _readout_section(metrics)
    )
    written = ["metrics.json", "report.md"]
    for ref in references:
        runs = []
        for ctl, by_h in traces.items():
            for h, by_ref in by_h.items():
                if ref.name in by_ref:
                    trace, errs = by_ref[ref.name]
                    runs.append((f"{ctl} {h}" if h != "-" else ctl, trace.states, errs))
        for suffix, draw in (("path", plots.track_path), ("errors", plots.track_errors)):
            name = f"plots/{ref.name}_{suffix}.png"
            draw(ref.states, runs, out / name)
            written.append(name)
    return written
