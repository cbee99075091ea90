"""The report a person reads: Markdown with the findings, RMSE tables, plots, data quality and provenance.

Reads only files: the evaluate stage's outputs (metrics.json required;
summary.json, eigenvalues.json, plots/ used when present), the ingest
report.json, the model directories' config.json / weights, params.yaml, and
the optional replay summary and tracking metrics. Numbers are printed with 4
significant digits; the tables hold exactly the metrics.json values at that
precision. The "Findings" sentences are computed from the same numbers
(`automatic_reading`). No timestamps: the same inputs give the same report.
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
    "x": "x",
    "y": "y",
    "yaw": "ψ",
    "vx": "v<sub>x</sub>",
    "vy": "v<sub>y</sub>",
    "yaw_rate": "ψ̇",
}
UNSTABLE_TOL = 1e-9  # |mu| above 1 + this counts as unstable (rounding of a unit eigenvalue is not)
SUBSYSTEM_SUFFIX = "-subsystem"  # as pipeline.evaluate names a model's interpretable subsystem
CONSTANT_VELOCITY = "constant_velocity"
# Channel groups of the findings. A group's score is the geometric mean of its channels' RMSE:
# unit-free for ranking (the ratio of two scores is the geometric mean of the per-channel ratios),
# and for positions it stays in metres.
GROUPS: dict[str, tuple[str, ...]] = {"positions": ("x", "y"), "velocities": ("vx", "vy", "yaw_rate")}
# The paper (Sec. IV, Table VI): DDK and DeepEDMD overwhelm WDDK and LRAN in position.
PAPER_FRONT, PAPER_BACK = ("ddk", "deepedmd"), ("wddk", "lran")
TOP_MODULI = 8  # eigenvalue moduli listed per model (the rest counted)
TRACK_COLUMNS = ("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate")
TRACK_HEADERS = ("P2P [m]", "Lat [m]", "ψ [rad]", "v<sub>x</sub> [m/s]", "v<sub>y</sub> [m/s]", "ψ̇ [rad/s]")
NAMES = {"constant_velocity": "constant velocity"}
CONTROLLER_NAMES = {"ddk": "DDK-MPC", "ltv": "LTV-MPC", "pure_pursuit": "pure pursuit"}


# ---------------------------------------------------------------- generic renderers


def esc(s: Any) -> str:
    """Text for a Markdown table cell: pipes escaped, one line."""
    return str(s).replace("|", "\\|").replace("\n", " ")


def fmt(v: Any) -> str:
    """One table cell: numbers to 4 significant digits, None as n/a."""
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.4g}"
    if isinstance(v, (list, tuple)):
        if len(v) <= 6 and all(not isinstance(x, (dict, list)) for x in v):
            return ", ".join(fmt(x) for x in v) or "–"
        return f"[{len(v)} items]"
    return esc(v)


def fmt_count(n: Any) -> str:
    """An integer with thousands separators (counts of frames, rows)."""
    return f"{int(n):,}" if isinstance(n, (int, np.integer)) and not isinstance(n, bool) else fmt(n)


def fmt_modulus(m: float) -> str:
    """|mu| with 4 decimals, or as many as it takes to tell it from 1 (1.00004, not 1.0000)."""
    m = float(m)
    if abs(m - 1.0) < 1e-12:  # an exact unit eigenvalue (an integrator, e.g. of the bicycle model's pose)
        return "1"
    for digits in range(4, 13):
        if round(m, digits) != 1.0:
            return f"{m:.{digits}f}"
    return f"{m:.12f}"


def fmt_factor(r: float) -> str:
    return f"{r:.1f}×" if round(r, 1) < 10 else f"{r:,.0f}×"


def ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def display_name(name: str) -> str:
    return NAMES.get(name, name)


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
    return markdown_table([key_header, value_header], [[esc(k), fmt(v)] for k, v in flatten(d).items()])


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError(path, f"{what} not found") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"{what} is not valid JSON ({exc.msg}, line {exc.lineno})") from None


def _num(v: Any) -> float | None:
    """A finite float, else None (missing keys, null, NaN, strings)."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        return None
    v = float(v)
    return v if np.isfinite(v) else None


# ---------------------------------------------------------------- RMSE tables


def channel_header(ch: str) -> str:
    return f"{SYMBOLS[ch]} [{UNITS[ch]}]"


def horizon_seconds(key: str) -> float:
    return float(str(key).rstrip("s"))


def horizon_label(key: str) -> str:
    """'2s' -> '100 (2 s)' (the steps at the 20 ms grid, as in the paper's Table VI)."""
    secs = horizon_seconds(key)
    return f"{round(secs / DT)} ({secs:g} s)"


def short_horizon(key: str) -> str:
    return f"{horizon_seconds(key):g} s"


def sorted_horizons(keys: Any) -> list[str]:
    return sorted(keys, key=horizon_seconds)


def _rmse(metrics: Mapping, name: str, h: str, ch: str) -> float | None:
    try:
        return _num(metrics[name][h][ch]["rmse"])
    except (KeyError, TypeError):
        return None


def horizon_table(model_metrics: Mapping[str, Mapping], stat: str = "rmse") -> str:
    """Table VI layout: rows horizons, columns the six channels with units."""
    rows = [[horizon_label(k), *(fmt(model_metrics[k][ch][stat]) for ch in STATE)] for k in sorted_horizons(model_metrics)]
    return markdown_table(["steps (20 ms)", *(channel_header(ch) for ch in STATE)], rows)


def comparison_table(metrics: Mapping[str, Mapping], horizon: str) -> str:
    """Rows models, columns channels at one horizon; the lowest RMSE of each column in bold."""
    names = [n for n in metrics if horizon in metrics[n]]
    rows = [[esc(n)] for n in names]
    for ch in STATE:
        vals = [_rmse(metrics, n, horizon, ch) for n in names]
        finite = [v for v in vals if v is not None]
        best = min(finite) if finite else None
        for row, v in zip(rows, vals):
            row.append(f"**{fmt(v)}**" if v is not None and v == best else fmt(v))
    return markdown_table(["model", *(channel_header(ch) for ch in STATE)], rows)


# ---------------------------------------------------------------- the automatic reading


def group_score(metrics: Mapping, name: str, h: str, channels: Sequence[str]) -> float | None:
    """Geometric mean of the channels' RMSE; None if any is missing or non-finite."""
    vals = [_rmse(metrics, name, h, ch) for ch in channels]
    if any(v is None for v in vals):
        return None
    return float(np.prod(vals) ** (1.0 / len(vals)))


def model_roles(metrics: Mapping, models: Mapping[str, Mapping] | None = None) -> dict[str, tuple[str, str | None]]:
    """name -> (kind, parent name if it is a model's interpretable subsystem else None).

    From evaluate's summary.json `models` block where given; else the kind is the
    name and `<name>-subsystem` is the subsystem of `<name>`.
    """
    models = models or {}
    out: dict[str, tuple[str, str | None]] = {}
    for name in metrics:
        info = models.get(name) if isinstance(models.get(name), Mapping) else {}
        is_sub = bool(info.get("subsystem", name.endswith(SUBSYSTEM_SUFFIX)))
        parent = name[: -len(SUBSYSTEM_SUFFIX)] if is_sub and name.endswith(SUBSYSTEM_SUFFIX) else (name if is_sub else None)
        kind = info.get("kind") or (parent if parent and parent != name else name)
        out[name] = (str(kind), parent)
    return out


def _ranked(metrics: Mapping, names: Sequence[str], h: str, channels: Sequence[str]) -> list[tuple[str, float]]:
    scored = [(n, group_score(metrics, n, h, channels)) for n in names]
    return sorted(((n, s) for n, s in scored if s is not None), key=lambda x: x[1])


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else float("inf")


def automatic_reading(
    metrics: Mapping[str, Mapping],
    models: Mapping[str, Mapping] | None = None,
    eigenvalues: Mapping[str, np.ndarray] | None = None,
) -> list[str]:
    """Sentences (Markdown) read off the metrics: who wins where, by what factor, where DDK ranks,
    whether the paper's ordering holds, and what the unstable models do.

    metrics: evaluate's metrics.json (model -> '2s' -> channel -> {'rmse', ...});
    models: evaluate's summary.json `models` (kinds, subsystem flags); eigenvalues: name -> mu.
    """
    roles = model_roles(metrics, models)
    full = [n for n in metrics if roles[n][1] is None]  # rankings are among whole models, not subsystems
    horizons = sorted_horizons({h for n in metrics for h in metrics[n]})
    cv = next((n for n in full if roles[n][0] == CONSTANT_VELOCITY), None)
    out: list[str] = []

    # 1. the winner per horizon and channel group
    if len(full) == 1:
        out.append(f"Only one model (**{full[0]}**) was evaluated: nothing to rank it against.")
    for h in horizons if len(full) > 1 else ():
        parts = []
        for group, chans in GROUPS.items():
            ranked = _ranked(metrics, full, h, chans)
            if not ranked:
                continue
            best, s0 = ranked[0]
            value = f" ({s0:.3g} m)" if group == "positions" else ""
            if len(ranked) == 1:
                parts.append(f"{group}: only **{best}** scored{value}")
                continue
            nxt, s1 = ranked[1]
            txt = f"{group}: **{display_name(best)}** best{value}, {fmt_factor(_ratio(s1, s0))} lower than {display_name(nxt)}"
            if cv is not None and best == cv:
                txt += " (no model beats the constant-velocity floor)"
            elif cv is not None and cv != nxt:
                s_cv = group_score(metrics, cv, h, chans)
                if s_cv is not None:
                    txt += f" and {fmt_factor(_ratio(s_cv, s0))} lower than constant velocity"
            elif cv is not None and cv == nxt:
                txt += " (the next best)"
            parts.append(txt)
        if parts:
            out.append(f"At **{short_horizon(h)}** — " + "; ".join(parts) + ".")

    # 2. where each DDK model ranks
    for name in [n for n in full if roles[n][0] == "ddk" and len(full) > 1]:
        ranks = {}
        for group, chans in GROUPS.items():
            rs = []
            for h in horizons:
                ranked = [n for n, _ in _ranked(metrics, full, h, chans)]
                rs.append(ordinal(ranked.index(name) + 1) if name in ranked else "n/a")
            ranks[group] = "/".join(rs)
        n_models = len(full)
        txt = (
            f"**{name}** ranks {ranks['positions']} on positions and {ranks['velocities']} on velocities "
            f"of {n_models} models ({' / '.join(short_horizon(h) for h in horizons)})"
        )
        h_last = horizons[-1]
        ranked = _ranked(metrics, full, h_last, GROUPS["positions"])
        mine = group_score(metrics, name, h_last, GROUPS["positions"])
        if ranked and mine is not None and ranked[0][0] != name:
            txt += (
                f"; at {short_horizon(h_last)} its position error is {fmt_factor(_ratio(mine, ranked[0][1]))} "
                f"the best's ({display_name(ranked[0][0])})"
            )
        out.append(txt + ".")

    # 3. the interpretable subsystems against their full model
    for sub in [n for n in metrics if roles[n][1] is not None and roles[n][1] in metrics]:
        parent = roles[sub][1]
        rs = [
            _ratio(a, b)
            for h in horizons
            if (a := group_score(metrics, sub, h, GROUPS["positions"])) is not None
            and (b := group_score(metrics, parent, h, GROUPS["positions"])) is not None
        ]
        if rs:
            span = fmt_factor(rs[0]) if len(rs) == 1 else f"{fmt_factor(min(rs))} to {fmt_factor(max(rs))}"
            out.append(f"The interpretable subsystem **{sub}** (physical states only) has {span} the position error of {parent} over the horizons.")

    # 4. the paper's ordering on position
    front = [n for n in full if roles[n][0] in PAPER_FRONT]
    back = [n for n in full if roles[n][0] in PAPER_BACK]
    claim = "The paper's ordering (DDK and DeepEDMD ahead of WDDK and LRAN on position)"
    if not front or not back:
        missing = [k for k in (*PAPER_FRONT, *PAPER_BACK) if k not in {roles[n][0] for n in full}]
        out.append(f"{claim} cannot be checked: no {', '.join(missing)} model was evaluated.")
    else:
        held, failed = [], []
        for h in horizons:
            f = [(n, s) for n in front if (s := group_score(metrics, n, h, GROUPS["positions"])) is not None]
            b = [(n, s) for n in back if (s := group_score(metrics, n, h, GROUPS["positions"])) is not None]
            if not f or not b:
                continue
            worst_f, best_b = max(f, key=lambda x: x[1]), min(b, key=lambda x: x[1])
            (held if worst_f[1] < best_b[1] else failed).append((h, worst_f, best_b))
        if not held and not failed:
            out.append(f"{claim} cannot be checked: no finite position errors.")
        elif not failed:
            h, wf, bb = held[-1]
            out.append(
                f"{claim} **holds** at every horizon (at {short_horizon(h)}: {wf[0]} {wf[1]:.4g} m, the worse of them, "
                f"against {bb[0]} {bb[1]:.4g} m, the better of the others)."
            )
        else:
            h, wf, bb = failed[-1]
            where = f"holds at {', '.join(short_horizon(x[0]) for x in held)} but " if held else ""
            out.append(
                f"{claim} {where}**does not hold** at {', '.join(short_horizon(x[0]) for x in failed)} "
                f"(at {short_horizon(h)}: {bb[0]} {bb[1]:.4g} m is not behind {wf[0]} {wf[1]:.4g} m)."
            )

    # 5. unstable learned models, and how their long-horizon error behaves
    unstable = []
    for name, mu in (eigenvalues or {}).items():
        mod = np.abs(np.asarray(mu))
        if not mod.size or mod.max() <= 1 + UNSTABLE_TOL:
            continue
        unstable.append(name)
        n_out, mmax = int((mod > 1 + UNSTABLE_TOL).sum()), float(mod.max())
        txt = f"**{name} is unstable**: {n_out} eigenvalue{'s' if n_out > 1 else ''} with |μ| > 1, max |μ| = {fmt_modulus(mmax)}"
        if horizons:
            steps = round(horizon_seconds(horizons[-1]) / DT)
            txt += f" (a mode grows ×{mmax**steps:.3g} over the {steps} steps of {short_horizon(horizons[-1])})"
        if name in metrics and len(horizons) > 1:
            h0, h1 = horizons[0], horizons[-1]
            a, b = (group_score(metrics, name, h, GROUPS["positions"]) for h in (h0, h1))
            if b is None:
                txt += f"; its {short_horizon(h1)} predictions are not finite"
            elif a is not None:
                ranked = _ranked(metrics, full, h1, GROUPS["positions"])
                txt += f"; its position error grows {fmt_factor(_ratio(b, a))} from {short_horizon(h0)} to {short_horizon(h1)}"
                best = next(((n, s) for n, s in ranked if n != name), None)
                if best is not None:
                    b0 = group_score(metrics, best[0], h0, GROUPS["positions"])
                    if b0:
                        txt += f" ({display_name(best[0])}, the best other model: {fmt_factor(_ratio(best[1], b0))})"
                    txt += f" and at {short_horizon(h1)} is {fmt_factor(_ratio(b, best[1]))} {display_name(best[0])}'s"
        out.append(txt + ".")
    if eigenvalues and not unstable:
        out.append("No model has an eigenvalue outside the unit circle.")

    # 6. non-finite predictions are named, not silently dropped from the rankings
    for name in metrics:
        bad = [h for h in horizons if any(_rmse(metrics, name, h, ch) is None for ch in STATE) and h in metrics[name]]
        if bad:
            out.append(f"**{name}** has non-finite errors at {', '.join(short_horizon(h) for h in bad)} (left out of the rankings there).")
    return out


# ---------------------------------------------------------------- eigenvalues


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
        return sum(1 for v in flatten(params).values() if _num(v) is not None)
    return 0 if cfg.get("kind") == CONSTANT_VELOCITY else None


def _training_block(cfg: Mapping) -> Mapping:
    for key in ("training", "training_summary", "summary"):
        if isinstance(cfg.get(key), Mapping):
            return cfg[key]
    return {}


def model_info(directory: Path) -> dict[str, Any]:
    """One model directory, summarised for the Models table (raw values, not yet formatted)."""
    directory = Path(directory)
    cfg = _read_json(directory / "config.json", "model config")
    if not isinstance(cfg, Mapping):
        raise InputError(directory / "config.json", "model config is not a JSON object")
    tr = _training_block(cfg)
    info: dict[str, Any] = {"kind": str(cfg.get("kind", "?")), "parameters": _param_count(directory, cfg)}
    lifted = (cfg.get("model") or {}).get("K") if isinstance(cfg.get("model"), Mapping) else None
    lifted = lifted or cfg.get("dictionary_size")
    info["lifted"] = lifted
    info["seconds"] = next((_num(tr[k]) for k in ("seconds", "fit_seconds_total", "fit_seconds", "wall_s") if _num(tr.get(k)) is not None), None)
    info["epochs"] = tr.get("epochs_run", tr.get("epochs"))
    info["steps"] = tr.get("steps")
    info["samples"] = tr.get("pairs", tr.get("samples"))
    info["stopped_by"] = tr.get("stopped_by")
    info["best_epoch"] = tr.get("best_epoch")
    info["best_val_loss"] = _num(tr.get("best_val_loss"))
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


def _nonzero(d: Any) -> dict[str, int]:
    return {str(k): int(v) for k, v in d.items() if _num(v)} if isinstance(d, Mapping) else {}


REASON_NOTES = {"unknown_id": " (CAN ids not in the DBC)"}


def _reasons(d: Mapping[str, int], notes: Mapping[str, str] | None = None) -> str:
    notes = notes or {}
    return ", ".join(f"{k.replace('_', ' ')} {fmt_count(v)}{notes.get(k, '')}" for k, v in d.items()) or "none"


def _coverage(cov: Any) -> str:
    """'100 % on every channel', or the channels below 100 % grouped by their (rounded) coverage."""
    if not isinstance(cov, Mapping) or not cov:
        return "n/a"
    low: dict[str, list[str]] = {}
    for k, v in cov.items():
        if _num(v) is not None and float(v) < 1.0:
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
    rej = {k: v for k, v in _nonzero(rec.get("rejected")).items() if k not in IGNORED_REASONS}
    if rej:
        issues.append("rejected " + _reasons(rej))
    for key, what in (("gaps", "gaps"), ("lines_skipped", "lines skipped")):
        if _num(rec.get(key)):
            issues.append(f"{fmt_count(rec[key])} {what}")
    if _nonzero(rec.get("bad_values")):
        issues.append("bad values " + _reasons(_nonzero(rec["bad_values"])))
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
        rows = [["logs", f"{fmt_count(n_logs)}" + (f" ({fmt_count(total['logs_failed'])} failed)" if _num(total.get("logs_failed")) else "")]]
        for key, what in (("frames_read", "frames read"), ("frames_decoded", "frames decoded"), ("decoded", "frames decoded")):
            if key in total:
                rows.append([what, fmt_count(total[key])])
        rej = _nonzero(total.get("rejected"))
        rows.append(["rejected", _reasons(rej, REASON_NOTES)])
        for key, what in (("lines_skipped", "lines skipped"), ("truncated_logs", "truncated logs")):
            if _num(total.get(key)):  # only when it happened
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
            unknown = sorted({int(_nonzero(r.get("rejected")).get("unknown_id", 0)) for _, r in recs})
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
    speed = _num(st.get("speed", (summary.get("timing") or {}).get("speed") if isinstance(summary.get("timing"), Mapping) else None))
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
                s = [_rmse(metrics, name, h, ch) for ch in STATE]
                b = [_rmse(batch, name, h, ch) for ch in STATE]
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
            trows.append([what, *(fmt(_num(v.get(p))) for p in ("p50", "p99", "max", "mean"))])
    lat = summary.get("latency_ms")
    if isinstance(lat, Mapping):
        trows.append(["latency per 20 ms step [ms]", *(fmt(_num(lat.get(p))) for p in ("p50", "p99", "max", "mean"))])
    if trows:
        extra = []
        if _num(timing.get("frames_per_s")) is not None:
            extra.append(f"{fmt_count(int(round(timing['frames_per_s'])))} frames/s")
        if _num(timing.get("realtime_factor")) is not None:
            extra.append(f"{timing['realtime_factor']:.3g}× real time")
        if lat is None:
            extra.append("latency not measured: frames queue when replaying as fast as possible, so only processing time is meaningful")
        elif isinstance(lat, Mapping) and _num(lat.get("merged_chunks")):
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
        rej = _nonzero(frames.get("rejected"))
        frows.append(["rejected", _reasons(rej)])
        frows.append(["dropped", _reasons(_nonzero(frames.get("dropped")))])
        for k, what in (
            ("insufficient_history", "windows skipped: insufficient history"),
            ("not_contiguous", "windows skipped: not contiguous on the stream"),
            ("incomplete", "windows incomplete at the end"),
        ):
            if _num(win.get(k)):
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
        "fallbacks": sum(int(v) for r in runs for v in (r.get("fallbacks") or {}).values() if _num(v) is not None),
    }
    for stat, fn in (("mean", np.mean), ("max", np.max)):
        row[stat] = {}
        for c in TRACK_COLUMNS:
            xs = [_num((r.get(stat) or {}).get(c)) for r in runs]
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
    return " / ".join(f"{v:.2f}" if (v := _num(t.get(k))) is not None else "n/a" for k in ("median", "p99", "max"))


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
        vals = [[_num((r.get(stat) or {}).get(c)) for c in TRACK_COLUMNS] for r in rows]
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


# ---------------------------------------------------------------- the stage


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
    metrics = _read_json(evaluate_dir / "metrics.json", "evaluation metrics")
    if not isinstance(metrics, Mapping) or not metrics:
        raise InputError(evaluate_dir / "metrics.json", "holds no models")
    summary = _read_json(evaluate_dir / "summary.json", "evaluation summary") if (evaluate_dir / "summary.json").is_file() else {}
    eig_file = evaluate_dir / "eigenvalues.json"
    eig_json = _read_json(eig_file, "eigenvalues") if eig_file.is_file() else {}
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
            cfg = _read_json(dirs[name] / "config.json", "model config")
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
    windows_png = [p for p in pngs if p.name.startswith("window")]
    others = [p for p in pngs if p.name not in ("rmse_vs_horizon.png", "eigenvalues.png") and p not in windows_png]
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
        md.append(replay_section(_read_json(Path(replay), "replay summary"), metrics, win.get("scored")))

    if track is not None and Path(track).is_file():
        md.append("## Closed-loop tracking (paper Table IX layout)\n")
        md.append(track_section(_read_json(Path(track), "tracking metrics")))
        tpngs = _copy_pngs(Path(track).parent / "plots", out_dir / "plots" / "track")
        # per reference: the path first, then its errors over time
        for p in sorted(tpngs, key=lambda p: (p.stem.rsplit("_", 1)[0], not p.stem.endswith("_path"), p.name)):
            md.append(f"![{p.stem}](plots/track/{p.name})\n")

    if ingest_report is not None:
        md.append("## Ingest quality\n")
        md.append(ingest_section(_read_json(Path(ingest_report), "ingest report")))

    md.append("## Provenance\n")
    md.append(mapping_table(provenance(params_path)))
    md.append("\n<details><summary>params.yaml</summary>\n\n```yaml\n" + params_text.rstrip() + "\n```\n\n</details>\n")

    path = out_dir / "report.md"
    path.write_text("\n".join(md))
    return path
