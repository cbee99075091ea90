"""Markdown building blocks of the report: cell formatting, tables, horizon labels, the RMSE tables.

Numbers are printed with 4 significant digits; the RMSE tables hold exactly the
metrics.json values at that precision, each with its interval over the windows
(`0.5878 [0.504, 0.685]`, bounds to 3 digits) where evaluate computed one, and
with the spread over seeds (`mean ± std`) where there were several.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pipeline.artifacts.results import Metrics, Ratio, Ratios, Stat, rmse
from pipeline.channels import DT, STATE, UNITS

SYMBOLS: dict[str, str] = {
    "x": "x",
    "y": "y",
    "yaw": "ψ",
    "vx": "v<sub>x</sub>",
    "vy": "v<sub>y</sub>",
    "yaw_rate": "ψ̇",
}
NAMES = {"constant_velocity": "constant velocity"}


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


def fmt_ratio(value: float, r: Ratio | None) -> str:
    """A factor with its paired interval over the windows, '1.8× [1.40, 2.17]'; the factor alone without one."""
    if r is None or not r.known:
        return fmt_factor(value)
    return f"{fmt_factor(value)} [{r.lo:.3g}, {r.hi:.3g}]"


def fmt_stat(s: Stat) -> str:
    """An RMSE cell: the value, its interval over the windows, the mean ± std over seeds (min–max) where known."""
    out = fmt(s.rmse)
    if s.rmse is not None and s.interval is not None:
        out += f" [{s.interval[0]:.3g}, {s.interval[1]:.3g}]"
    if s.seed_mean is not None and s.seed_std is not None and s.seed_min is not None and s.seed_max is not None:
        out += f"; seeds {s.seed_mean:.3g} ± {s.seed_std:.2g} ({s.seed_min:.3g}–{s.seed_max:.3g})"
    return out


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


def rmse_of(metrics: Metrics, name: str, h: str, ch: str) -> float | None:
    return rmse(metrics, name, h, ch)


def horizon_table(by_horizon: Mapping[str, Mapping[str, Stat]], stat: str = "rmse") -> str:
    """Table VI layout (one model's figures by horizon and channel): rows horizons, columns the six channels with units;
    the RMSE with its interval over the windows (and the spread over seeds) where known."""
    cell = fmt_stat if stat == "rmse" else (lambda s: fmt(getattr(s, stat)))
    rows = [[horizon_label(k), *(cell(by_horizon[k][ch]) for ch in STATE)] for k in sorted_horizons(by_horizon)]
    return markdown_table(["steps (20 ms)", *(channel_header(ch) for ch in STATE)], rows)


def comparison_table(metrics: Metrics, horizon: str, ratios: Ratios | None = None) -> str:
    """Rows models, columns channels at one horizon, each RMSE with its interval over the windows. In bold: the
    lowest RMSE of each column and, given `ratios`, every model whose paired ratio to it has an interval
    containing 1 (the windows do not tell them apart)."""
    names = [n for n in metrics if horizon in metrics[n]]
    rows = [[esc(n)] for n in names]
    for ch in STATE:
        vals = [rmse_of(metrics, n, horizon, ch) for n in names]
        finite = [v for v in vals if v is not None]
        low = min(finite) if finite else None
        best = next((n for n, v in zip(names, vals) if v is not None and v == low), None)
        for row, n, v in zip(rows, names, vals):
            tied = best is not None and ratios is not None and _tied(ratios.get(horizon, ch, n, best))
            text = fmt_stat(metrics[n][horizon][ch])
            row.append(f"**{text}**" if v is not None and (v == low or tied) else text)
    return markdown_table(["model", *(channel_header(ch) for ch in STATE)], rows)


def _tied(r: Ratio | None) -> bool:
    return r is not None and r.known and not r.distinguishable
