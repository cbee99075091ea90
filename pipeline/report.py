"""The report a person reads: Markdown with the RMSE tables, plots, data quality and provenance.

Reads only files: the evaluate stage's outputs (metrics.json required;
summary.json, eigenvalues.json, plots/ used when present), the ingest
report.json, the model directories' config.json / weights, params.yaml, and
optional extra JSON summaries (replay, track) rendered as generic tables.
Numbers are printed with 4 significant digits; the tables hold exactly the
metrics.json values at that precision. No timestamps: the same inputs give the
same report.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pipeline.channels import DT, STATE, UNITS
from pipeline.errors import InputError

SYMBOLS: dict[str, str] = {
    "x": "x", "y": "y", "yaw": "ψ", "vx": "v<sub>x</sub>", "vy": "v<sub>y</sub>", "yaw_rate": "ψ̇",
}
UNSTABLE_TOL = 1e-9  # |mu| above 1 + this counts as unstable (rounding of a unit eigenvalue is not)


# ---------------------------------------------------------------- generic renderers


def fmt(v: Any) -> str:
    """One table cell: numbers to 4 significant digits, None as n/a."""
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        if len(v) <= 6 and all(not isinstance(x, (dict, list)) for x in v):
            return ", ".join(fmt(x) for x in v) or "–"
        return f"[{len(v)} items]"
    return str(v).replace("|", "\\|").replace("\n", " ")


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A Markdown table; cells already strings are kept (so callers may bold them)."""
    cells = [[c if isinstance(c, str) else fmt(c) for c in row] for row in rows]
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in cells]
    return "\n".join(lines) + "\n"


def flatten(d: Mapping, prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> {'a.b.c': leaf}; lists of scalars stay leaves."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def mapping_table(d: Mapping, key_header: str = "item", value_header: str = "value") -> str:
    return markdown_table([key_header, value_header], [[k, fmt(v)] for k, v in flatten(d).items()])


def records_table(records: Mapping[str, Mapping] | Sequence[Mapping], name_header: str = "name") -> str:
    """One row per record, one column per (flattened) key in first-seen order."""
    items = list(records.items()) if isinstance(records, Mapping) else [(str(i), r) for i, r in enumerate(records)]
    flat = [(name, flatten(r) if isinstance(r, Mapping) else {"value": r}) for name, r in items]
    cols: list[str] = []
    for _, f in flat:
        cols += [k for k in f if k not in cols]
    return markdown_table([name_header, *cols], [[name, *(fmt(f.get(c)) for c in cols)] for name, f in flat])


# ---------------------------------------------------------------- the sections


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError(path, f"{what} not found") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"{what} is not valid JSON ({exc.msg}, line {exc.lineno})") from None


def channel_header(ch: str) -> str:
    return f"{SYMBOLS[ch]} [{UNITS[ch]}]"


def horizon_label(key: str) -> str:
    """'2s' -> '100 (2 s)' (the steps at the 20 ms grid, as in the paper's Table VI)."""
    secs = float(key.rstrip("s"))
    return f"{round(secs / DT)} ({secs:g} s)"


def horizon_table(model_metrics: Mapping[str, Mapping], stat: str = "rmse") -> str:
    """Table VI layout: rows horizons, columns the six channels with units."""
    keys = sorted(model_metrics, key=lambda k: float(k.rstrip("s")))
    rows = [[horizon_label(k), *(fmt(model_metrics[k][ch][stat]) for ch in STATE)] for k in keys]
    return markdown_table(["steps (20 ms)", *(channel_header(ch) for ch in STATE)], rows)


def comparison_table(metrics: Mapping[str, Mapping], horizon: str) -> str:
    """Rows models, columns channels at one horizon; the lowest RMSE of each column in bold."""
    names = [n for n in metrics if horizon in metrics[n]]
    rows = [[n] for n in names]
    for ch in STATE:
        vals = [metrics[n][horizon][ch]["rmse"] for n in names]
        finite = [v for v in vals if v is not None]
        best = min(finite) if finite else None
        for row, v in zip(rows, vals):
            row.append(f"**{fmt(v)}**" if v is not None and v == best else fmt(v))
    return markdown_table(["model", *(channel_header(ch) for ch in STATE)], rows)


def parse_eigenvalues(obj: Any) -> np.ndarray | None:
    """Eigenvalues from {'real': [...], 'imag': [...]}, [[re, im], ...] or [re, ...]; None if absent."""
    if obj is None:
        return None
    if isinstance(obj, Mapping) and "real" in obj:
        return np.asarray(obj["real"], dtype=float) + 1j * np.asarray(obj.get("imag", np.zeros(len(obj["real"]))), dtype=float)
    arr = np.asarray(obj, dtype=float)
    if arr.ndim == 2 and arr.shape[1] == 2:
        return arr[:, 0] + 1j * arr[:, 1]
    if arr.ndim == 1:
        return arr.astype(np.complex128)
    return None


def eigenvalue_section(eigs: Mapping[str, np.ndarray]) -> str:
    lines = []
    rows = []
    for name, mu in eigs.items():
        mod = np.sort(np.abs(mu))[::-1]
        unstable = mod > 1 + UNSTABLE_TOL
        rows.append([name, len(mu), f"{mod.max():.6f}" if len(mod) else "n/a", f"{mod.min():.6f}" if len(mod) else "n/a",
                     f"**{int(unstable.sum())} unstable**" if unstable.any() else "0 (stable)"])
    lines.append(markdown_table(["model", "eigenvalues", "max \\|μ\\|", "min \\|μ\\|", "\\|μ\\| > 1"], rows))
    for name, mu in eigs.items():
        mod = np.sort(np.abs(mu))[::-1]
        cells = [f"**{m:.4f} (unstable)**" if m > 1 + UNSTABLE_TOL else f"{m:.4f}" for m in mod]
        lines.append(f"\n{name} moduli: " + ", ".join(cells) + "\n")
    return "\n".join(lines)


def model_info(directory: Path) -> dict[str, Any]:
    """Kind, parameter count (from the safetensors header) and training summary of a model directory."""
    cfg = _read_json(directory / "config.json", "model config")
    info: dict[str, Any] = {"kind": cfg.get("kind", "?")}
    weights = directory / "weights.safetensors"
    if weights.is_file():
        from safetensors import SafetensorError, safe_open

        try:
            with safe_open(str(weights), framework="numpy") as f:
                info["parameters"] = int(sum(int(np.prod(f.get_slice(k).get_shape())) for k in f.keys()))
        except (SafetensorError, OSError, ValueError) as exc:
            raise InputError(weights, f"not a safetensors file ({exc})") from None
        info["weights_bytes"] = weights.stat().st_size
    for key in ("training", "training_summary", "summary"):
        if isinstance(cfg.get(key), Mapping):
            info.update({f"training.{k}": v for k, v in flatten(cfg[key]).items()})
            break
    return info


def model_dirs(models: Path | Sequence[Path] | None) -> dict[str, Path]:
    """Model name (directory name) -> directory: one model dir, a folder of them, or a list."""
    if models is None:
        return {}
    paths = [Path(models)] if isinstance(models, (str, Path)) else [Path(p) for p in models]
    out: dict[str, Path] = {}
    for p in paths:
        if (p / "config.json").is_file():
            out[p.name] = p
        elif p.is_dir():
            out.update({c.name: c for c in sorted(p.iterdir()) if (c / "config.json").is_file()})
        else:
            raise InputError(p, "not a model directory or a folder of them")
    return out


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


def ingest_section(rep: Any) -> str:
    if not isinstance(rep, Mapping):
        return "The ingest report is not a mapping.\n"
    parts = []
    total = rep.get("total")
    if isinstance(total, Mapping):
        parts.append("Totals:\n\n" + mapping_table(total))
    logs = rep.get("logs")
    if isinstance(logs, (Mapping, list)) and logs:
        def scalar(r: Mapping) -> dict:
            return {k: v for k, v in r.items() if not isinstance(v, (Mapping, list))}

        if isinstance(logs, Mapping):
            recs = {k: scalar(v) for k, v in logs.items() if isinstance(v, Mapping)}
        else:  # a list of per-log records naming their log: index them by its file name
            recs = {
                Path(str(v.get("log", i))).name: {k: x for k, x in scalar(v).items() if k not in ("log", "output")}
                for i, v in enumerate(logs)
                if isinstance(v, Mapping)
            }
        parts.append("Per log:\n\n" + records_table(recs, "log"))
    if not parts:
        parts.append(mapping_table(rep))
    return "\n".join(parts)


# ---------------------------------------------------------------- the stage


def run_report(
    evaluate_dir: str | Path,
    ingest_report: str | Path | None,
    models_dirs: Path | Sequence[Path] | None,
    params_path: str | Path,
    out_dir: str | Path,
    extras: Mapping[str, str | Path] | None = None,
) -> Path:
    """Write out_dir/report.md (and copy the plots beside it); returns the report's path.

    extras: section title -> JSON file (e.g. {"Replay": results/replay/summary.json});
    a missing file is skipped, so optional stages can be absent.
    """
    evaluate_dir, out_dir, params_path = Path(evaluate_dir), Path(out_dir), Path(params_path)
    metrics = _read_json(evaluate_dir / "metrics.json", "evaluation metrics")
    if not isinstance(metrics, Mapping) or not metrics:
        raise InputError(evaluate_dir / "metrics.json", "holds no models")
    summary = _read_json(evaluate_dir / "summary.json", "evaluation summary") if (evaluate_dir / "summary.json").is_file() else {}
    eig_file = evaluate_dir / "eigenvalues.json"
    eig_json = _read_json(eig_file, "eigenvalues") if eig_file.is_file() else {}
    dirs = model_dirs(models_dirs)
    if not params_path.is_file():
        raise InputError(params_path, "params file not found")

    md: list[str] = ["# DDK vehicle model: evaluation report\n"]
    split = summary.get("split", "test")
    win = summary.get("windows", {})
    md.append(
        f"Open-loop multi-step prediction on the stored **{split}** windows "
        f"({win.get('scored', '?')} scored"
        + "".join(f", {n} skipped: {k.replace('_', ' ')}" for k, n in win.get("skipped", {}).items() if n)
        + "). RMSE per window over steps 1..H in the window's vehicle frame, averaged over windows.\n"
    )

    md.append("## Prediction RMSE\n")
    for name, m in metrics.items():
        md.append(f"### {name}\n")
        info = summary.get("models", {}).get(name, {})
        if info.get("non_finite_windows"):
            md.append(f"**{info['non_finite_windows']} window(s) with non-finite predictions (values n/a).**\n")
        md.append(horizon_table(m))
        md.append("\nMax |error| over windows and steps:\n\n" + horizon_table(m, "max_abs"))
    if len(metrics) > 1:
        md.append("## Comparison (best per column in bold)\n")
        keys = sorted({k for m in metrics.values() for k in m}, key=lambda k: float(k.rstrip("s")))
        for k in keys:
            md.append(f"### {horizon_label(k)}\n")
            md.append(comparison_table(metrics, k))

    plots_src = evaluate_dir / "plots"
    pngs = sorted(plots_src.glob("*.png")) if plots_src.is_dir() else []
    if pngs:
        (out_dir / "plots").mkdir(parents=True, exist_ok=True)
        for p in pngs:
            shutil.copyfile(p, out_dir / "plots" / p.name)
        md.append("## Plots\n")
        order = sorted(pngs, key=lambda p: (p.name != "rmse_vs_horizon.png", p.name.startswith("eigen"), p.name))
        for p in order:
            md.append(f"![{p.stem}](plots/{p.name})\n")

    eigs: dict[str, np.ndarray] = {}
    for name in metrics:
        mu = parse_eigenvalues(eig_json.get(name))
        if mu is None and name in dirs:
            mu = parse_eigenvalues(_read_json(dirs[name] / "config.json", "model config").get("eigenvalues"))
        if mu is not None and len(mu):
            eigs[name] = mu
    if eigs:
        md.append("## Eigenvalues of the linear latent model\n")
        md.append(eigenvalue_section(eigs))

    if dirs:
        md.append("## Models\n")
        md.append(records_table({name: model_info(d) for name, d in dirs.items()}, "model"))

    if ingest_report is not None:
        md.append("## Ingest quality\n")
        md.append(ingest_section(_read_json(Path(ingest_report), "ingest report")))

    for title, path in (extras or {}).items():
        if Path(path).is_file():
            md.append(f"## {title}\n")
            md.append(mapping_table(_read_json(Path(path), f"{title} summary")))

    md.append("## Provenance\n")
    md.append(mapping_table(provenance(params_path)))
    params_text = params_path.read_text()
    try:
        yaml.safe_load(params_text)
    except yaml.YAMLError:
        raise InputError(params_path, "not valid YAML") from None
    md.append("\n<details><summary>params.yaml</summary>\n\n```yaml\n" + params_text.rstrip() + "\n```\n\n</details>\n")

    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "report.md"
    path.write_text("\n".join(md))
    return path
