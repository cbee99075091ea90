"""The report's model sections: eigenvalues of the linear latent models and the Models table."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.report.findings import CONSTANT_VELOCITY, UNSTABLE_TOL
from pipeline.report.markdown import esc, flatten, fmt, fmt_count, fmt_modulus, markdown_table, num, read_json

TOP_MODULI = 8  # eigenvalue moduli listed per model (the rest counted)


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


def _moduli_list(mod: np.ndarray, top: int = TOP_MODULI) -> str:
    """Largest moduli, equal ones (conjugate pairs) merged as '×2', the rest counted."""
    mod = np.sort(mod)[::-1]
    groups: list[tuple[str, float, int]] = []
    for m in mod:
        s = fmt_modulus(m)
        if groups and groups[-1][0] == s:
            groups[-1] = (s, groups[-1][1], groups[-1][2] + 1)
        else:
            groups.append((s, float(m), 1))
    cells = []
    shown = 0
    for s, m, k in groups:
        if shown >= top:
            break
        cell = s + (f" ×{k}" if k > 1 else "")
        cells.append(f"**{cell} (unstable)**" if m > 1 + UNSTABLE_TOL else cell)
        shown += k
    rest = len(mod) - shown
    if rest > 0:
        n_out = int((mod[shown:] > 1 + UNSTABLE_TOL).sum())
        cells.append(f"… {rest} more ≤ {fmt_modulus(mod[shown])}" + (f" (**{n_out} of them unstable**)" if n_out else ""))
    return ", ".join(cells)


def eigenvalue_section(eigs: Mapping[str, np.ndarray]) -> str:
    rows = []
    for name, mu in eigs.items():
        mod = np.abs(mu)
        n_out = int((mod > 1 + UNSTABLE_TOL).sum())
        n_unit = int((np.abs(mod - 1) <= UNSTABLE_TOL).sum())  # marginal: integrators (e.g. a pose from a velocity)
        flag = f"**{n_out} unstable**" if n_out else ("0 (stable)" if not n_unit else f"0 (marginal: {n_unit} at \\|μ\\| = 1)")
        rows.append([esc(name), len(mu), fmt_modulus(mod.max()), fmt_modulus(mod.min()), flag, int((mod > 0.999).sum())])
    lines = [markdown_table(["model", "eigenvalues", "max \\|μ\\|", "min \\|μ\\|", "\\|μ\\| > 1", "\\|μ\\| > 0.999"], rows)]
    lines.append("Largest moduli (conjugate pairs as ×2):\n")
    lines += [f"- {name}: {_moduli_list(np.abs(mu))}" for name, mu in eigs.items()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- models


def _param_count(directory: Path, cfg: Mapping) -> int | None:
    weights = directory / "weights.safetensors"
    if weights.is_file():
        from safetensors import SafetensorError, safe_open

        try:
            with safe_open(str(weights), framework="numpy") as f:
                return int(sum(int(np.prod(f.get_slice(k).get_shape())) for k in f.keys()))
        except (SafetensorError, OSError, ValueError) as exc:
            raise InputError(weights, f"not a safetensors file ({exc})") from None
    params = cfg.get("parameters")
    if isinstance(params, Mapping):  # fitted physical parameters (the bicycle model)
        return sum(1 for v in flatten(params).values() if num(v) is not None)
    return 0 if cfg.get("kind") == CONSTANT_VELOCITY else None


def _training_block(cfg: Mapping) -> Mapping:
    for key in ("training", "training_summary", "summary"):
        if isinstance(cfg.get(key), Mapping):
            return cfg[key]
    return {}


def model_info(directory: Path) -> dict[str, Any]:
    """One model directory, summarised for the Models table (raw values, not yet formatted)."""
    directory = Path(directory)
    cfg = read_json(directory / "config.json", "model config")
    if not isinstance(cfg, Mapping):
        raise InputError(directory / "config.json", "model config is not a JSON object")
    tr = _training_block(cfg)
    info: dict[str, Any] = {"kind": str(cfg.get("kind", "?")), "parameters": _param_count(directory, cfg)}
    lifted = (cfg.get("model") or {}).get("K") if isinstance(cfg.get("model"), Mapping) else None
    lifted = lifted or cfg.get("dictionary_size")
    info["lifted"] = lifted
    info["seconds"] = next((num(tr[k]) for k in ("seconds", "fit_seconds_total", "fit_seconds", "wall_s") if num(tr.get(k)) is not None), None)
    info["epochs"] = tr.get("epochs_run", tr.get("epochs"))
    info["steps"] = tr.get("steps")
    info["samples"] = tr.get("pairs", tr.get("samples"))
    info["stopped_by"] = tr.get("stopped_by")
    info["best_epoch"] = tr.get("best_epoch")
    info["best_val_loss"] = num(tr.get("best_val_loss"))
    w = cfg.get("weights")
    if isinstance(w, Mapping) and w.get("sha256") and (directory / str(w.get("file", "weights.safetensors"))).is_file():
        digest = hashlib.sha256((directory / str(w.get("file", "weights.safetensors"))).read_bytes()).hexdigest()
        info["weights_match"] = digest == w["sha256"]
    return info


def models_table(infos: Mapping[str, Mapping], eigs: Mapping[str, np.ndarray], evaluated: Sequence[str]) -> str:
    ref = next((i for i in infos.values() if i["kind"] == "ddk"), None)
    rows = []
    for name, i in infos.items():
        kind = i["kind"] + (f", {i['lifted']} lifted" if i.get("lifted") else "")
        if i.get("steps") is not None or i.get("epochs") is not None:
            budget = f"{fmt_count(i.get('steps')) if i.get('steps') is not None else '?'} / {fmt(i.get('epochs'))}"
        elif i.get("samples") is not None:
            budget = f"least squares, {fmt_count(i['samples'])} samples"
        else:
            budget = "no fit" if i["kind"] == CONSTANT_VELOCITY else "–"
        stopped = i.get("stopped_by") or "–"
        if i.get("stopped_by") and i.get("best_epoch") is not None:
            stopped += f" (best epoch {i['best_epoch']})"
        mu = eigs.get(name)
        mmax = float(np.abs(mu).max()) if mu is not None and len(mu) else None
        notes = []
        if ref is not None and i is not ref and i.get("epochs") is not None and ref.get("epochs") is not None and i["epochs"] != ref["epochs"]:
            notes.append(f"{'fewer' if i['epochs'] < ref['epochs'] else 'more'} epochs than ddk ({i['epochs']} vs {ref['epochs']})")
        if i.get("stopped_by") == "diverged":
            notes.append("**training diverged**")
        elif i.get("stopped_by") == "max_minutes":
            notes.append("wall-clock cap (not bit-reproducible)")
        if mmax is not None and mmax > 1 + UNSTABLE_TOL:
            notes.append("**unstable (\\|μ\\| > 1)**")
        if i.get("weights_match") is False:
            notes.append("**weights differ from the sha256 in config.json**")
        if name not in evaluated:
            notes.append("not in this evaluation")
        rows.append(
            [
                esc(name),
                esc(kind),
                fmt_count(i["parameters"]) if i.get("parameters") is not None else "–",
                f"{i['seconds']:.1f}" if i.get("seconds") is not None else "–",
                budget,
                esc(stopped),
                fmt(i.get("best_val_loss")) if i.get("best_val_loss") is not None else "–",
                (f"**{fmt_modulus(mmax)}**" if mmax > 1 + UNSTABLE_TOL else fmt_modulus(mmax)) if mmax is not None else "–",
                "; ".join(notes) or "–",
            ]
        )
    headers = ["model", "kind", "parameters", "training time [s]", "steps / epochs", "stopped by", "best val loss", "max \\|μ\\|", "note"]
    return markdown_table(headers, rows)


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
