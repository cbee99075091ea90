"""The track stage's edges: its inputs read from the episodes folder, its outputs (metrics.json, report.md, plots)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddk.normalise import Normalisation
from pipeline import plots
from pipeline.artifacts import tracking
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.artifacts.results import validate
from pipeline.artifacts.tracking import Tracking
from pipeline.report.sections import table_ix
from pipeline.track.controllers import TrackConfig
from pipeline.track.references import Reference, references_from_episodes


def summary_table(metrics: dict) -> str:
    """The paper's Table IX of the track stage's metrics (the rows it aggregated once), as the report renders it."""
    return table_ix(validate(Tracking, metrics, "track metrics").table_ix)


def load_test_references(episodes_dir: str | Path, cfg: TrackConfig) -> tuple[list[Reference], Normalisation]:
    """The test-split references, smoothed as cfg.reference_smoothing_s says, and the episodes' normalisation
    (read through the artifacts layer)."""
    ep = EpisodesFolder(episodes_dir)
    norm = ep.normalisation
    refs: list[Reference] = []
    if cfg.references:
        test = ep.split("test")
        logged = tuple(norm.control_names) if set(norm.control_names) <= set(test.columns) else ()
        refs = references_from_episodes(test, cfg.references, cfg.reference_s, cfg.seed, preview_steps=max(cfg.horizons), controls=logged)
        refs = [r.smoothed(cfg.reference_smoothing_s) for r in refs]
    return refs, norm


def load_training_segments(episodes_dir: str | Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """(states (T, 6), controls (T, 2)) physical, per episode of the training split (for the least-squares read-out)."""
    return [(e.states, e.controls) for e in EpisodesFolder(episodes_dir).episodes("train")]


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
    """metrics.json (`Tracking`), report.md (Table IX), plots, as one sealed folder; returns the file names."""
    table = summary_table(metrics)
    with tracking.writer(out) as w:
        w.write_json(tracking.METRICS, metrics)
        w.write_text(
            tracking.REPORT,
            f"# Closed-loop P2P tracking on the {(metrics.get('plant') or {}).get('name', 'synthetic SUV')}\n\n"
            f"References: {', '.join(r.name for r in references)}. Errors are absolute, "
            "mean and max over all references (mean of the runs' means, max of their maxes). T_s QP is the OSQP update + "
            "solve per 20 ms step (median of the runs' medians, max of their p99 / max); step is the whole controller "
            "call (frame change, encoding or linearisation and QP rebuild, solve). `ddk` is DDK-MPC with the configured "
            "output matrix and pose (track.output, track.pose), `ddk_latent_pose` the same with the pose read from the latent "
            "instead of integrated from the predicted velocities, `ddk_<other>` the same controller with another output "
            "matrix (track.compare_outputs).\n\n" + table + _readout_section(metrics),
        )
        written = [tracking.METRICS, tracking.REPORT]
        written += _write_plots(w.path, traces, references)
    return written


def write_skipped(out: str | Path, plant: dict, why: str) -> list[str]:
    """The track stage's folder when no closed loop could run (`Tracking.skipped`): metrics.json and report.md say
    why, plots/ is empty; every output DVC expects is there, so the report still follows."""
    metrics = tracking.tracking_dict([], {}, [], plant=plant) | {"skipped": why}
    validate(Tracking, metrics, "track metrics")
    with tracking.writer(out) as w:
        w.write_json(tracking.METRICS, metrics)
        w.write_text(tracking.REPORT, f"# Closed-loop P2P tracking: skipped\n\n{why}\n")
        (w.path / tracking.PLOTS).mkdir()
    return [tracking.METRICS, tracking.REPORT]


def _write_plots(out: Path, traces: dict, references: list[Reference]) -> list[str]:
    written = []
    for ref in references:
        runs, controls = [], []
        for ctl, by_h in traces.items():
            for h, by_ref in by_h.items():
                if ref.name in by_ref:
                    trace, errs = by_ref[ref.name]
                    label = f"{ctl} {h}" if h != "-" else ctl
                    runs.append((label, trace.states, errs))
                    controls.append((label, trace.controls, plots.diverged_at(errs)))
        for suffix, draw in (("path", plots.track_path), ("errors", plots.track_errors)):
            name = f"plots/{ref.name}_{suffix}.png"
            draw(ref.states, runs, out / name)
            written.append(name)
        name = f"plots/{ref.name}_controls.png"
        plots.track_controls(ref.controls, controls, out / name)
        written.append(name)
    return written
