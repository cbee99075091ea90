"""The report's "Training envelope": the splits' ranges, the share of scored windows outside what training saw,
every model's RMSE inside and outside it, and the finding when a split is scored mostly outside.

From evaluate's envelope.json (`pipeline.episodes.envelope` defines the quantities, the box and the rule), so
the section and the finding read the same numbers.
"""

from __future__ import annotations

from collections.abc import Sequence

from pipeline.artifacts.results import Envelope, QuantityRange, SubsetCell
from pipeline.channels import STATE
from pipeline.report.markdown import channel_header, esc, fmt, fmt_count, horizon_label, markdown_table, sorted_horizons

NAMES = {
    "vx": "speed v<sub>x</sub>",
    "yaw_rate": "yaw rate ψ̇",
    "lat_accel": "lateral acceleration",
    "steer": "steering",
    "pedal": "pedal",
    "accel": "acceleration command",
}
PLAIN = {
    "vx": "speed",
    "yaw_rate": "yaw rate",
    "lat_accel": "lateral acceleration",
    "steer": "steering",
    "pedal": "pedal",
    "accel": "acceleration command",
}


def _quantity(env: Envelope, q: str, names: dict[str, str] = NAMES) -> str:
    info = env.quantities[q]
    source = f", {info.source}" if info.source != q else ""
    return f"{names.get(q, q)} [{info.unit}{source}]"


def _pct(share: float) -> str:
    return f"{100 * share:.0f} %"


def _cell(c: SubsetCell | None) -> str:
    if c is None or c.rmse is None:
        return "n/a"
    return fmt(c.rmse) + (f" [{c.interval[0]:.3g}, {c.interval[1]:.3g}]" if c.interval is not None else "")


def ranges_table(env: Envelope) -> str:
    """Rows quantity and split: min, 1st and 99th percentile, max; the training envelope's bounds on the train row."""
    rows = []
    for q in env.quantities:
        for i, s in enumerate(env.ranges):
            r: QuantityRange = env.ranges[s][q]
            box = [fmt(env.box.lo[q]), fmt(env.box.hi[q])] if s == env.box.split else ["", ""]
            rows.append([_quantity(env, q) if i == 0 else "", esc(s), fmt(r.min), fmt(r.p1), fmt(r.p99), fmt(r.max), *box])
    return markdown_table(["quantity", "split", "min", "1st pct", "99th pct", "max", "envelope from", "envelope to"], rows)


def rmse_tables(env: Envelope, models: Sequence[str], horizons: Sequence[str]) -> str:
    """Per horizon: each model's RMSE on the windows inside the envelope and on those outside, with the interval
    over those windows where there are at least `min_windows_for_interval`."""
    subsets = [(what, env.rmse[what]) for what in ("inside", "outside") if env.rmse[what].windows]
    if not subsets:
        return ""
    few = env.min_windows_for_interval
    label = {
        what: f"{what} ({fmt_count(sub.windows)}" + (": too few windows for an interval)" if sub.windows < few else ")") for what, sub in subsets
    }
    out = []
    for h in sorted_horizons(horizons):
        rows = []
        for name in models:
            for i, (what, sub) in enumerate(subsets):
                by_ch = sub.models.get(name, {}).get(h)
                if by_ch is None:
                    continue
                rows.append([esc(name) if i == 0 else "", label[what], *(_cell(by_ch.get(ch)) for ch in STATE)])
        if rows:
            out.append(f"### {horizon_label(h)}, inside and outside the envelope\n")
            out.append(markdown_table(["model", "windows", *(channel_header(ch) for ch in STATE)], rows))
    return "\n".join(out)


def envelope_section(env: Envelope, models: Sequence[str], horizons: Sequence[str]) -> str:
    w = env.windows
    lo, hi = env.box.low_percentile, env.box.high_percentile
    parts = [
        "## Training envelope\n",
        f"What the model saw in training and what it is scored on: each quantity over the rows of the {env.box.split} and "
        f"{esc(env.split)} splits. The training envelope is the {env.box.split} split's {lo:g}th–{hi:g}th percentile interval "
        f"of every quantity; a {esc(env.split)} window lies outside it when more than {_pct(env.max_outside_share)} of its rows "
        "leave that box on any quantity.\n",
        ranges_table(env),
    ]
    share = f"**{_pct(w.share_outside)}**" if env.majority_outside else _pct(w.share_outside)
    by_q = [f"{PLAIN.get(q, q)} {fmt_count(n)}" for q, n in w.outside_by_quantity.items() if n]
    parts.append(
        f"{fmt_count(w.outside)} of {fmt_count(w.scored)} {esc(env.split)} windows ({share}) lie outside the training envelope"
        + (f" (windows that one quantity alone takes outside: {', '.join(by_q)})" if by_q else "")
        + "."
        + (
            f" By the same rule {_pct(w.train_share_outside)} of the {env.box.split} split's own {fmt_count(w.train_stretches)} "
            "stretches of a window's length lie outside: the share its rare conditions alone give."
            if w.train_share_outside is not None
            else ""
        )
        + "\n"
    )
    tables = rmse_tables(env, models, horizons)
    if tables:
        parts.append(
            "RMSE (mean over the windows of the per-window RMSE, as in the tables above) on the windows inside and on those "
            f"outside the envelope, each with its interval over those windows where there are at least {env.min_windows_for_interval}:\n"
        )
        parts.append(tables)
    return "\n".join(parts)


def _exceeds(env: Envelope) -> list[str]:
    """'speed up to 32 m/s (training envelope 3.1 to 20.8)' for each quantity the scored split leaves the box on."""
    scored = env.ranges[env.split]
    out = []
    for q, n in env.windows.outside_by_quantity.items():
        if not n:
            continue
        lo, hi, s = env.box.lo[q], env.box.hi[q], scored[q]
        ends = [f"up to {s.max:.3g}"] if s.max > hi else []
        ends += [f"down to {s.min:.3g}"] if s.min < lo else []
        out.append(f"{PLAIN.get(q, q)} {' and '.join(ends) or 'beyond'} {env.quantities[q].unit} (training envelope {lo:.3g} to {hi:.3g})")
    return out


def envelope_findings(env: Envelope | None) -> list[str]:
    """The finding when the scored split lies mostly (> 50 % of its windows) outside the training envelope."""
    if env is None or not env.majority_outside:
        return []
    w = env.windows
    what = _exceeds(env)
    return [
        f"**The {esc(env.split)} split lies mostly outside what the model saw in training**: {fmt_count(w.outside)} of "
        f"{fmt_count(w.scored)} windows ({_pct(w.share_outside)}) leave the training envelope"
        + (f" ({'; '.join(what)})" if what else "")
        + ". Its errors measure extrapolation beyond the training data, not how well the models fit the conditions they "
        "were trained on (see Training envelope)."
    ]
