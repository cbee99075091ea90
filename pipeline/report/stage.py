"""The report stage: read the stages' outputs through the artifacts layer, write report.md with its plots.

Inputs: the evaluate folder (required), the ingest folder, the model folders,
params.yaml, and the optional replay and track outputs. Every input is a sealed
stage folder, checked when read; an optional stage whose output is absent did not
run, and the report says so (and why, where the pipeline plan can tell). The
"Findings" sentences are computed from the same numbers (`automatic_reading`).
No timestamps: the same inputs give the same report.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.artifacts import replay as replay_artifact
from pipeline.artifacts import tracking as tracking_artifact
from pipeline.artifacts.evaluation import Evaluation, read_evaluation
from pipeline.artifacts.folder import FolderWriter
from pipeline.artifacts.ingested import IngestedFolder
from pipeline.artifacts.models import ModelSummary, model_dirs, model_summary
from pipeline.artifacts.replay import ReplayResult, read_replay
from pipeline.artifacts.results import Metrics
from pipeline.artifacts.tracking import TrackingFolder, read_tracking
from pipeline.channels import STATE
from pipeline.config import model_names, read_params
from pipeline.plan import PLANT_MODEL, explain
from pipeline.report.envelope import envelope_findings, envelope_section
from pipeline.report.findings import LATENT_POSE_SUFFIX, automatic_reading, model_roles
from pipeline.report.markdown import (
    comparison_table,
    esc,
    fmt_count,
    horizon_label,
    horizon_table,
    mapping_table,
    markdown_table,
)
from pipeline.report.models import eigenvalue_section, models_table, pose_section
from pipeline.report.sections import exports_section, ingest_section, provenance, replay_section, track_section

STAGE = "report"
STEP_PLOT = "step_error.png"  # evaluate's per-step plot


@dataclass(frozen=True)
class Optional:
    """An optional stage's output: its result when it ran, else why it did not."""

    stage: str
    result: ReplayResult | TrackingFolder | None
    why: str = ""


def stage_folder(path: str | Path, file_name: str) -> Path:
    """A stage's folder, given either the folder or a file inside it (e.g. results/evaluate/replay/summary.json)."""
    p = Path(path)
    return p.parent if p.name == file_name else p


def plan_rows(params: object) -> dict[str, dict[str, Any]]:
    """The pipeline plan (`pipeline.plan.explain`) by stage name, {} for params without a pipeline: section
    (a report run outside a pipeline)."""
    if not isinstance(params, Mapping) or "pipeline" not in params:
        return {}
    return {str(r["stage"]): r for r in explain(params)}


def read_optional(
    stage: str,
    path: str | Path | None,
    file_name: str,
    reader: Callable[[Path], ReplayResult | TrackingFolder],
    plan: Mapping[str, Any] | None = None,
) -> Optional:
    """An optional stage's output, judged against the pipeline plan's row for it (when there is one): a stage the
    plan leaves out did not run, whatever an earlier pipeline left on disk; one it runs must have its output."""
    folder = None if path is None else stage_folder(path, file_name)
    if plan is not None and not plan["runs"]:
        why = f"not part of this pipeline: {plan['why']}"
        if folder is not None and folder.exists():
            why += f" (the output at {folder} is from an earlier pipeline and is not used)"
        return Optional(stage, None, why)
    if folder is None:
        return Optional(stage, None, "not part of this pipeline (no output given to the report)")
    if not folder.exists():
        if plan is not None:
            return Optional(stage, None, f"**expected ({plan['why']}) but {folder} does not exist: rerun the {stage} stage**")
        return Optional(stage, None, f"did not run: {folder} does not exist (the stage is not part of this pipeline for this data)")
    return Optional(stage, reader(folder), "" if plan is None else plan["why"])


def _copy_plots(names: Sequence[str], source: Callable[[str], Path], dst: Path) -> list[Path]:
    """Copy the (checked) plots into dst; returns their new paths."""
    out = []
    for name in sorted(names):
        dst.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source(name), dst / name)
        out.append(dst / name)
    return out


def step_section(ev: Evaluation) -> str:
    """The error at step 0 (the current state, read back through each model) and step 1 of every model, from
    evaluate's per-step curves: a read-out floor is a step-0 row above 0 (the plot evaluate drew shows all steps)."""
    if not ev.curves:
        return ""
    rows = [
        [esc(name) if k == 0 else "", str(k), *(f"{float(c[k, j]):.3g}" for j in range(len(STATE)))] for name, c in ev.curves.items() for k in (0, 1)
    ]
    return (
        "## Error from step 0\n\n"
        "RMSE over windows at the first prediction steps; step 0 is the current state read back through the "
        "model (exact = 0; a read-out floor shows here and in the per-step plot above):\n\n" + markdown_table(["model", "step", *STATE], rows)
    )


def _what(o: Optional) -> str:
    if isinstance(o.result, ReplayResult):
        n = len(o.result.summary.logs)
        return f"{n} log{'s' if n != 1 else ''} replayed" + (" (interrupted)" if o.result.summary.interrupted else "")
    if isinstance(o.result, TrackingFolder):
        if o.result.tracking.skipped:
            return f"skipped: {o.result.tracking.skipped}"
        n = len(o.result.tracking.references)
        return f"{len(o.result.tracking.table_ix)} Table IX rows over {n} reference{'s' if n != 1 else ''}"
    return ""


def _ran(o: Optional) -> str:
    """yes | no | skipped (it ran and found nothing it could do: its output says why)."""
    if isinstance(o.result, TrackingFolder) and o.result.tracking.skipped:
        return "**skipped**"
    return "yes" if o.result is not None else "no"


def stages_section(opts: Sequence[Optional], plan: Mapping[str, Mapping[str, Any]] | None = None) -> str:
    """Which stages ran and why: every stage of the pipeline plan when there is one (params.yaml's pipeline:
    section), else the optional stages alone; an optional stage's row says what its output holds."""
    by_stage = {o.stage: o for o in opts}
    rows = []
    if plan:
        for name, r in plan.items():
            o = by_stage.get(name)
            if o is None:
                rows.append([esc(name), "yes" if r["runs"] else "no", esc(str(r["why"])), ""])
            else:
                rows.append([esc(name), _ran(o), esc(o.why) if o.result is None else esc(str(r["why"])), esc(_what(o))])
        return markdown_table(["stage", "ran", "why", "output"], rows)
    for o in opts:
        rows.append([o.stage, "no", esc(o.why), ""] if o.result is None else [o.stage, _ran(o), "", esc(_what(o))])
    return markdown_table(["optional stage", "ran", "why", "output"], rows)


def plant_section(tr: TrackingFolder, metrics: Metrics, infos: Mapping[str, ModelSummary], split: str) -> str:
    """For an identified plant: what it is, its own open-loop prediction error (the physics row of the
    evaluation) and the plausibility of the fit, since tracking it says nothing about the real car beyond it."""
    plant = tr.tracking.plant or {}
    if plant.get("kind") != "identified":
        return ""
    model = Path(str(plant.get("model") or PLANT_MODEL)).name
    out = [
        f"The plant is the **{esc(str(plant.get('name', 'identified plant')))}**: the `{esc(model)}` model stepped in closed loop, "
        "not the real car. Tracking errors below are against that model; how far it is from the car is its own prediction "
        f"error on the {esc(split)} windows:\n"
    ]
    if model in metrics:
        out.append(horizon_table(metrics[model]))
    else:
        out.append(f"**No evaluation of `{esc(model)}` in this report: the plant's own error is unknown.**\n")
    plaus = plant.get("plausibility")
    warnings = list(plaus.get("warnings") or []) if isinstance(plaus, Mapping) else []
    fitted = infos[model].plausibility if model in infos else None
    if not warnings and fitted is not None:
        warnings = list(fitted.warnings)
    out += [f"- **{esc(w)}**" for w in warnings]
    return "\n".join(out) + "\n"


def run_report(
    evaluate_dir: str | Path,
    ingest_report: str | Path | None,
    models_dirs: Path | Sequence[Path] | None,
    params_path: str | Path | None,
    out_dir: str | Path,
    replay: str | Path | None = None,
    track: str | Path | None = None,
) -> Path:
    """Write out_dir/report.md with its plots (a sealed folder); returns the report's path.

    ingest_report: the ingest folder (or its report.json); replay / track: the replay and track
    stages' folders (or their summary.json / metrics.json). An optional output that does not
    exist is a stage that did not run: the report says so.
    """
    out_dir = Path(out_dir)
    params_path = None if params_path is None else Path(params_path)
    params = read_params(params_path)  # the params rule's file (None: the built-in defaults), checked as every stage checks it
    params_text = params_path.read_text(encoding="utf-8-sig") if params_path is not None else None
    ev = read_evaluation(evaluate_dir)
    metrics, summary = ev.metrics, ev.summary
    dirs = model_dirs(models_dirs)
    if isinstance(params, Mapping) and "models" in params:
        # Only the models params.yaml lists: a folder an earlier model list left under models/ is not this pipeline's.
        listed = set(model_names(params_path))
        dirs = {name: d for name, d in dirs.items() if name in listed}
    infos = {name: model_summary(d) for name, d in dirs.items()}
    ingest = IngestedFolder(stage_folder(ingest_report, "report.json")).report if ingest_report is not None else None
    plan = plan_rows(params)
    opt_replay = read_optional("replay", replay, replay_artifact.SUMMARY, read_replay, plan.get("replay"))
    opt_track = read_optional("track", track, tracking_artifact.METRICS, read_tracking, plan.get("track"))

    eigs: dict[str, np.ndarray] = {}
    for name in [*metrics, *(d for d in dirs if d not in metrics)]:
        mu = ev.eigenvalues.get(name)
        if mu is None and name in infos:
            mu = infos[name].eigenvalues
        if mu is not None and len(mu):
            eigs[name] = mu
    horizons = ev.horizons

    with FolderWriter(out_dir, STAGE) as w:
        md: list[str] = ["# DDK vehicle model: evaluation report\n"]
        win = summary.windows
        n_sub = sum(1 for _, parent in model_roles(metrics, summary.models).values() if parent is not None)
        n_pose = sum(1 for name in metrics if name.endswith(LATENT_POSE_SUFFIX))
        parts = [f"{n_sub} interpretable subsystem{'s' if n_sub > 1 else ''}"] if n_sub else []
        parts += (
            [f"{n_pose} kinematic- or per-step-pose model{'s' if n_pose > 1 else ''} with the pose read from z (`-latent_pose`)"] if n_pose else []
        )
        md.append(
            f"Open-loop multi-step prediction of {len(metrics)} models"
            + (f" (including {' and '.join(parts)})" if parts else "")
            + f" on the stored **{summary.split}** windows "
            f"({fmt_count(win.scored)} scored"
            + "".join(f", {n} skipped: {k.replace('_', ' ')}" for k, n in win.skipped.items() if n)
            + f") at horizons {', '.join(horizon_label(h) for h in horizons)} steps. RMSE per window over steps 1..H in the "
            "window's vehicle frame, averaged over windows.\n"
        )

        md.append("## Findings\n")
        md.append(
            "Computed from the tables below. Positions = x, y; velocities = v<sub>x</sub>, v<sub>y</sub>, ψ̇; a group's "
            "error is the geometric mean of its channels' RMSE (in metres for positions), so a factor is the geometric "
            "mean of the per-channel ratios.\n"
        )
        findings = envelope_findings(ev.envelope) + automatic_reading(metrics, summary.models, eigs, ev.ratios)  # the envelope qualifies the rest
        md.append("\n".join(f"- {s}" for s in findings) + "\n")

        if len(metrics) > 1:
            if ev.ratios is not None:
                md.append("## Comparison (best per column in bold, and every model the windows do not tell from it)\n")
                md.append(
                    f"Each RMSE with its {ev.ratios.level:.0%} interval over the {fmt_count(win.scored)} windows (percentile bootstrap, "
                    f"{fmt_count(ev.ratios.resamples)} resamples, every model on the same resampled windows); a model is bold with "
                    "the best when the interval of its ratio to the best's RMSE contains 1.\n"
                )
            else:
                md.append("## Comparison (best per column in bold)\n")
            for k in horizons:
                md.append(f"### {horizon_label(k)}\n")
                md.append(comparison_table(metrics, k, ev.ratios))

        if ev.envelope is not None:
            md.append(envelope_section(ev.envelope, list(metrics), horizons))

        pngs = _copy_plots(ev.plots, ev.plot, w.path / "plots")
        by_name = {p.name: p for p in pngs}
        if "rmse_vs_horizon.png" in by_name:
            md.append("![RMSE against horizon, all models](plots/rmse_vs_horizon.png)\n")
        if STEP_PLOT in by_name:
            md.append("![Error at each prediction step from step 0, all models](plots/step_error.png)\n")
        md.append(step_section(ev))
        if "ddk" in summary.models:  # the trained DDK of this run can leave Python (ddk export)
            ddk_info = infos.get("ddk")
            md.append(
                exports_section(
                    input_lag_s=ddk_info.input_lag_s if ddk_info else (),
                    coordinates=ddk_info.coordinates if ddk_info else None,
                    members=len(ddk_info.members) if ddk_info and ddk_info.members else 1,
                )
            )
        windows_png = [p for p in pngs if p.name.startswith("window")]
        others = [p for p in pngs if p.name not in ("rmse_vs_horizon.png", STEP_PLOT, "eigenvalues.png") and p not in windows_png]
        if windows_png or others:
            md.append("## Predicted against true (sample test windows, vehicle frame)\n")
            md += [f"![{p.stem}](plots/{p.name})\n" for p in [*windows_png, *others]]

        md.append("## Prediction RMSE per model (paper Table VI layout)\n")
        for name, m in metrics.items():
            md.append(f"### {name}\n")
            info = summary.models.get(name)
            if info is not None and info.non_finite_windows:
                md.append(f"**{info.non_finite_windows} window(s) with non-finite predictions (values n/a).**\n")
            md.append(horizon_table(m))
            md.append("<details><summary>max |error| over windows and steps</summary>\n\n" + horizon_table(m, "max_abs") + "\n</details>\n")

        if eigs:
            md.append("## Eigenvalues of the linear latent models\n")
            md.append(eigenvalue_section(eigs))
            if "eigenvalues.png" in by_name:
                md.append("![eigenvalues](plots/eigenvalues.png)\n")

        if infos:
            md.append("## Models\n")
            order = [*(n for n in metrics if n in infos), *(n for n in infos if n not in metrics)]  # as the tables above
            md.append(models_table({name: infos[name] for name in order}, eigs, list(metrics)))
            md.append("## Pose read-out per horizon\n")
            md.append(pose_section({name: infos[name] for name in order}, summary.horizons))

        md.append("## Stages: what ran and why\n" if plan else "## Optional stages\n")
        md.append(stages_section([opt_replay, opt_track], plan))

        if isinstance(opt_replay.result, ReplayResult):
            md.append("## CAN replay: streaming against batch\n")
            md.append(replay_section(opt_replay.result, metrics, win.scored))

        if isinstance(opt_track.result, TrackingFolder) and opt_track.result.tracking.skipped:
            md.append("## Closed-loop tracking: skipped\n")
            md.append(f"**The track stage ran no closed loop:** {esc(opt_track.result.tracking.skipped)}\n")
            md.append(
                "The tables above (open-loop prediction, models, ingest) are unaffected. With more varied driving in the "
                "training split (steering both ways at speed) or the car's lf, lr checked in its profile, refit the physics "
                "baseline and rerun `dvc repro`.\n"
            )
        elif isinstance(opt_track.result, TrackingFolder):
            tr = opt_track.result
            md.append("## Closed-loop tracking (paper Table IX layout)\n")
            md.append(track_section(tr.tracking))
            md.append(plant_section(tr, metrics, infos, summary.split))
            tpngs = _copy_plots(tr.plots, tr.plot, w.path / "plots" / "track")
            # per reference: the path first, then its errors over time
            for p in sorted(tpngs, key=lambda p: (p.stem.rsplit("_", 1)[0], not p.stem.endswith("_path"), p.name)):
                md.append(f"![{p.stem}](plots/track/{p.name})\n")

        if ingest is not None:
            md.append("## Ingest quality\n")
            md.append(ingest_section(ingest))

        md.append("## Provenance\n")
        md.append(mapping_table(provenance(params_path)))
        if params_text is not None:
            md.append("\n<details><summary>params.yaml</summary>\n\n```yaml\n" + params_text.rstrip() + "\n```\n\n</details>\n")
        w.write_text("report.md", "\n".join(md))
    return out_dir / "report.md"
