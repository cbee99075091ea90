"""The report stage: read the stages' outputs, write report.md with its plots beside it.

Reads only files: the evaluate stage's outputs (metrics.json required;
summary.json, eigenvalues.json, plots/ used when present), the ingest
report.json, the model directories' config.json / weights, params.yaml, and
the optional replay summary and tracking metrics. The "Findings" sentences are
computed from the same numbers (`automatic_reading`). No timestamps: the same
inputs give the same report.
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import yaml

from pipeline.channels import STATE as STATE_NAMES
from pipeline.errors import InputError
from pipeline.report.findings import automatic_reading, model_roles
from pipeline.report.markdown import comparison_table, fmt_count, horizon_label, horizon_table, mapping_table, read_json, sorted_horizons
from pipeline.report.models import eigenvalue_section, model_dirs, model_info, models_table, parse_eigenvalues
from pipeline.report.sections import ingest_section, provenance, replay_section, track_section


def step_zero_table(curves_dir: Path) -> str:
    """The error at step 0 (the current state, read back through each model) and step 1 of every model,
    from evaluate's per-step curves (curves/<model>.csv): a read-out floor is a step-0 row above 0."""
    files = sorted(curves_dir.glob("*.csv")) if curves_dir.is_dir() else []
    if not files:
        return ""
    lines = [
        "## Error from step 0\n",
        "RMSE over windows at the first prediction steps; step 0 is the current state read back through the "
        "model (exact = 0; a read-out floor shows here and in the per-step plot above):\n",
        "| model | step | " + " | ".join(STATE_NAMES) + " |",
        "|---|---|" + "---|" * len(STATE_NAMES),
    ]
    for f in files:
        try:
            rows = np.genfromtxt(f, delimiter=",", names=True, max_rows=2)
            cells = [[float(rows[ch][k]) for ch in STATE_NAMES] for k in (0, 1)]
        except (ValueError, IndexError, KeyError) as e:
            raise InputError(f, f"not a per-step curve with step 0 and 1 rows and columns {list(STATE_NAMES)} ({e})") from None
        for k, vals in enumerate(cells):
            lines.append(f"| {f.stem if k == 0 else ''} | {k} | " + " | ".join(f"{v:.3g}" for v in vals) + " |")
    return "\n".join(lines) + "\n"


def _copy_pngs(src: Path, dst: Path) -> list[Path]:
    """Copy src/*.png into dst (emptied first, so no stale figure of an earlier run stays linked)."""
    pngs = sorted(src.glob("*.png")) if src.is_dir() else []
    if dst.is_dir():
        for old in dst.glob("*.png"):
            old.unlink()
    if pngs:
        dst.mkdir(parents=True, exist_ok=True)
        for p in pngs:
            shutil.copyfile(p, dst / p.name)
    return [dst / p.name for p in pngs]


def run_report(
    evaluate_dir: str | Path,
    ingest_report: str | Path | None,
    models_dirs: Path | Sequence[Path] | None,
    params_path: str | Path,
    out_dir: str | Path,
    replay: str | Path | None = None,
    track: str | Path | None = None,
) -> Path:
    """Write out_dir/report.md (and copy the plots beside it); returns the report's path.

    replay: the replay stage's summary JSON; track: the track stage's metrics.json (its
    plots/ folder beside it is linked when present). A missing optional file is skipped,
    so optional stages can be absent.
    """
    evaluate_dir, out_dir, params_path = Path(evaluate_dir), Path(out_dir), Path(params_path)
    metrics = read_json(evaluate_dir / "metrics.json", "evaluation metrics")
    if not isinstance(metrics, Mapping) or not metrics:
        raise InputError(evaluate_dir / "metrics.json", "holds no models")
    summary = read_json(evaluate_dir / "summary.json", "evaluation summary") if (evaluate_dir / "summary.json").is_file() else {}
    eig_file = evaluate_dir / "eigenvalues.json"
    eig_json = read_json(eig_file, "eigenvalues") if eig_file.is_file() else {}
    dirs = model_dirs(models_dirs)
    if not params_path.is_file():
        raise InputError(params_path, "params file not found")
    params_text = params_path.read_text()
    try:
        yaml.safe_load(params_text)
    except yaml.YAMLError:
        raise InputError(params_path, "not valid YAML") from None
    out_dir.mkdir(parents=True, exist_ok=True)

    eigs: dict[str, np.ndarray] = {}
    for name in [*metrics, *(d for d in dirs if d not in metrics)]:
        mu = parse_eigenvalues(eig_json.get(name)) if isinstance(eig_json, Mapping) else None
        if mu is None and name in dirs:
            cfg = read_json(dirs[name] / "config.json", "model config")
            mu = parse_eigenvalues(cfg.get("eigenvalues")) if isinstance(cfg, Mapping) else None
        if mu is not None and len(mu):
            eigs[name] = mu
    horizons = sorted_horizons({k for m in metrics.values() for k in m})

    md: list[str] = ["# DDK vehicle model: evaluation report\n"]
    split = summary.get("split", "test")
    win = summary.get("windows", {})
    n_sub = sum(1 for _, parent in model_roles(metrics, summary.get("models")).values() if parent is not None)
    md.append(
        f"Open-loop multi-step prediction of {len(metrics)} models"
        + (f" (including {n_sub} interpretable subsystem{'s' if n_sub > 1 else ''})" if n_sub else "")
        + f" on the stored **{split}** windows "
        f"({fmt_count(win.get('scored', '?'))} scored"
        + "".join(f", {n} skipped: {k.replace('_', ' ')}" for k, n in win.get("skipped", {}).items() if n)
        + f") at horizons {', '.join(horizon_label(h) for h in horizons)} steps. RMSE per window over steps 1..H in the "
        "window's vehicle frame, averaged over windows.\n"
    )

    md.append("## Findings\n")
    md.append(
        "Computed from the tables below. Positions = x, y; velocities = v<sub>x</sub>, v<sub>y</sub>, ψ̇; a group's "
        "error is the geometric mean of its channels' RMSE (in metres for positions), so a factor is the geometric "
        "mean of the per-channel ratios.\n"
    )
    md.append("\n".join(f"- {s}" for s in automatic_reading(metrics, summary.get("models"), eigs)) + "\n")

    if len(metrics) > 1:
        md.append("## Comparison (best per column in bold)\n")
        for k in horizons:
            md.append(f"### {horizon_label(k)}\n")
            md.append(comparison_table(metrics, k))

    pngs = _copy_pngs(evaluate_dir / "plots", out_dir / "plots")
    by_name = {p.name: p for p in pngs}
    if "rmse_vs_horizon.png" in by_name:
        md.append("![RMSE against horizon, all models](plots/rmse_vs_horizon.png)\n")
    if "step_error.png" in by_name:
        md.append("![Error at each prediction step from step 0, all models](plots/step_error.png)\n")
    md.append(step_zero_table(evaluate_dir / "curves"))
    windows_png = [p for p in pngs if p.name.startswith("window")]
    others = [p for p in pngs if p.name not in ("rmse_vs_horizon.png", "step_error.png", "eigenvalues.png") and p not in windows_png]
    if windows_png or others:
        md.append("## Predicted against true (sample test windows, vehicle frame)\n")
        md += [f"![{p.stem}](plots/{p.name})\n" for p in [*windows_png, *others]]

    md.append("## Prediction RMSE per model (paper Table VI layout)\n")
    for name, m in metrics.items():
        md.append(f"### {name}\n")
        info = summary.get("models", {}).get(name, {})
        if info.get("non_finite_windows"):
            md.append(f"**{info['non_finite_windows']} window(s) with non-finite predictions (values n/a).**\n")
        md.append(horizon_table(m))
        md.append("<details><summary>max |error| over windows and steps</summary>\n\n" + horizon_table(m, "max_abs") + "\n</details>\n")

    if eigs:
        md.append("## Eigenvalues of the linear latent models\n")
        md.append(eigenvalue_section(eigs))
        if "eigenvalues.png" in by_name:
            md.append("![eigenvalues](plots/eigenvalues.png)\n")

    if dirs:
        md.append("## Models\n")
        order = [*(n for n in metrics if n in dirs), *(n for n in dirs if n not in metrics)]  # as the tables above
        md.append(models_table({name: model_info(dirs[name]) for name in order}, eigs, list(metrics)))

    if replay is not None and Path(replay).is_file():
        md.append("## CAN replay: streaming against batch\n")
        md.append(replay_section(read_json(Path(replay), "replay summary"), metrics, win.get("scored")))

    if track is not None and Path(track).is_file():
        md.append("## Closed-loop tracking (paper Table IX layout)\n")
        md.append(track_section(read_json(Path(track), "tracking metrics")))
        tpngs = _copy_pngs(Path(track).parent / "plots", out_dir / "plots" / "track")
        # per reference: the path first, then its errors over time
        for p in sorted(tpngs, key=lambda p: (p.stem.rsplit("_", 1)[0], not p.stem.endswith("_path"), p.name)):
            md.append(f"![{p.stem}](plots/track/{p.name})\n")

    if ingest_report is not None:
        md.append("## Ingest quality\n")
        md.append(ingest_section(read_json(Path(ingest_report), "ingest report")))

    md.append("## Provenance\n")
    md.append(mapping_table(provenance(params_path)))
    md.append("\n<details><summary>params.yaml</summary>\n\n```yaml\n" + params_text.rstrip() + "\n```\n\n</details>\n")

    path = out_dir / "report.md"
    path.write_text("\n".join(md))
    return path
