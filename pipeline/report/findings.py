"""The report's "Findings": sentences computed from the evaluation numbers, one function per kind of finding.

`automatic_reading` strings the blocks together in a fixed order: the winner per
horizon and channel group, where each DDK model ranks, the interpretable
subsystems against their full model, the paper's ordering on position, the
unstable models, and the models with non-finite errors.

A channel group's score is the geometric mean of its channels' RMSE: unit-free
for ranking (the ratio of two scores is the geometric mean of the per-channel
ratios), and for positions it stays in metres.

Where evaluate wrote ratios.json, every factor carries its paired interval over
the windows, and no sentence claims an order the interval does not support: a
ratio whose interval contains 1 is "not distinguishable", a rank counts only the
models whose lower error the interval supports, and the paper's ordering holds,
fails or is undecided on every pair's interval.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.artifacts.evaluation import ModelInfo
from pipeline.artifacts.results import Metrics, Ratio, Ratios
from pipeline.channels import DT, GROUPS, STATE
from pipeline.report.markdown import (
    display_name,
    fmt_factor,
    fmt_modulus,
    fmt_ratio,
    horizon_seconds,
    ordinal,
    rmse_of,
    short_horizon,
    sorted_horizons,
)

UNSTABLE_TOL = 1e-9  # |mu| above 1 + this counts as unstable (rounding of a unit eigenvalue is not)
SUBSYSTEM_SUFFIX = "-subsystem"  # as pipeline.evaluate names a model's interpretable subsystem
LATENT_POSE_SUFFIX = "-latent_pose"  # as pipeline.evaluate names a kinematic-pose model scored with the pose read from z
CONSTANT_VELOCITY = "constant_velocity"
# The paper (Sec. IV, Table VI): DDK and DeepEDMD overwhelm WDDK and LRAN in position.
PAPER_FRONT, PAPER_BACK = ("ddk", "deepedmd"), ("wddk", "lran")


def group_score(metrics: Metrics, name: str, h: str, channels: Sequence[str]) -> float | None:
    """Geometric mean of the channels' RMSE; None if any is missing or non-finite."""
    got = [rmse_of(metrics, name, h, ch) for ch in channels]
    vals = [v for v in got if v is not None]
    if len(vals) < len(got):
        return None
    return float(np.prod(vals) ** (1.0 / len(vals)))


def model_roles(metrics: Metrics, models: Mapping[str, ModelInfo] | None = None) -> dict[str, tuple[str, str | None]]:
    """name -> (kind, parent name if it is a model's interpretable subsystem else None).

    From evaluate's summary.json `models` block where given; else the kind is the
    name and `<name>-subsystem` is the subsystem of `<name>`.
    """
    models = models or {}
    out: dict[str, tuple[str, str | None]] = {}
    for name in metrics:
        info = models.get(name)
        is_sub = info.subsystem if info is not None else name.endswith(SUBSYSTEM_SUFFIX)
        parent = name[: -len(SUBSYSTEM_SUFFIX)] if is_sub and name.endswith(SUBSYSTEM_SUFFIX) else (name if is_sub else None)
        kind = (info.kind if info is not None else None) or (parent if parent and parent != name else name)
        out[name] = (str(kind), parent)
    return out


def ranked(metrics: Metrics, names: Sequence[str], h: str, channels: Sequence[str]) -> list[tuple[str, float]]:
    """(name, group score) of the models that have one, best first."""
    scored = [(n, group_score(metrics, n, h, channels)) for n in names]
    return sorted(((n, s) for n, s in scored if s is not None), key=lambda x: x[1])


def ratio(a: float, b: float) -> float:
    return a / b if b > 0 else float("inf")


@dataclass(frozen=True)
class Evaluation:
    """What every finding reads: the metrics, each model's role, the whole models and the horizons."""

    metrics: Metrics
    roles: Mapping[str, tuple[str, str | None]]
    full: list[str]  # rankings are among whole models, not subsystems
    horizons: list[str]
    ratios: Ratios | None = None

    @classmethod
    def of(cls, metrics: Metrics, models: Mapping[str, ModelInfo] | None = None, ratios: Ratios | None = None) -> Evaluation:
        roles = model_roles(metrics, models)
        full = [n for n in metrics if roles[n][1] is None]
        return cls(metrics, roles, full, sorted_horizons({h for n in metrics for h in metrics[n]}), ratios)

    def ratio(self, h: str, group: str, a: str, b: str) -> Ratio | None:
        """a's score over b's with its interval over the windows; None where evaluate computed none."""
        r = self.ratios.get(h, group, a, b) if self.ratios is not None else None
        return r if r is not None and r.known else None

    def factor(self, h: str, group: str, a: str, b: str) -> str:
        """'1.8× [1.40, 2.17]': a's score over b's, with its interval where known."""
        sa, sb = self.score(a, h, group), self.score(b, h, group)
        value = ratio(sa, sb) if sa is not None and sb is not None else float("nan")
        return fmt_ratio(value, self.ratio(h, group, a, b))

    def tied(self, h: str, group: str, a: str, b: str) -> bool:
        """The interval of a's score over b's contains 1: the windows do not order the two."""
        r = self.ratio(h, group, a, b)
        return r is not None and not r.distinguishable

    def better(self, h: str, group: str, a: str, b: str) -> bool:
        """a's lower score than b's is supported (by the interval where known, else by the numbers)."""
        r = self.ratio(h, group, a, b)
        if r is not None:
            return r.hi is not None and r.hi < 1.0
        sa, sb = self.score(a, h, group), self.score(b, h, group)
        return sa is not None and sb is not None and sa < sb

    @property
    def constant_velocity(self) -> str | None:
        return next((n for n in self.full if self.roles[n][0] == CONSTANT_VELOCITY), None)

    def score(self, name: str, h: str, group: str = "positions") -> float | None:
        """A group's score (GROUPS), or one channel's RMSE where `group` names a channel."""
        return group_score(self.metrics, name, h, GROUPS.get(group, (group,)))

    def ranked(self, h: str, group: str) -> list[tuple[str, float]]:
        return ranked(self.metrics, self.full, h, GROUPS[group])

    @staticmethod
    def family(name: str) -> str:
        """The model a scored name belongs to: `<name>-latent_pose` is a view of `<name>` (the same network and
        velocities, another pose read-out), so rankings set a model against the others, not against its views."""
        return name.removesuffix(LATENT_POSE_SUFFIX)

    @property
    def models(self) -> int:
        """How many models the rankings count: whole models, each with its views once."""
        return len({self.family(n) for n in self.full})


def winners(ev: Evaluation) -> list[str]:
    """1. The winner per horizon and channel group, by what factor, against the constant-velocity floor."""
    out: list[str] = []
    full, cv = ev.full, ev.constant_velocity
    if len(full) == 1:
        out.append(f"Only one model (**{full[0]}**) was evaluated: nothing to rank it against.")
    for h in ev.horizons if len(full) > 1 else ():
        parts = []
        for group in GROUPS:
            rk = ev.ranked(h, group)
            if not rk:
                continue
            best, s0 = rk[0]
            value = f" ({s0:.3g} m)" if group == "positions" else ""
            if len(rk) == 1:
                parts.append(f"{group}: only **{best}** scored{value}")
                continue
            # the runner-up is another model, not a view of the winner (a kinematic-pose model's latent-pose
            # view shares its velocities, so the two always tie there)
            rivals = [(n, s) for n, s in rk[1:] if ev.family(n) != ev.family(best)]
            if not rivals:
                parts.append(f"{group}: only **{display_name(best)}** and its own views scored{value}")
                continue
            nxt, s1 = rivals[0]
            if ev.tied(h, group, nxt, best):
                txt = (
                    f"{group}: **{display_name(best)}** lowest{value} but **not distinguishable** from {display_name(nxt)} "
                    f"({ev.factor(h, group, nxt, best)})"
                )
            else:
                txt = f"{group}: **{display_name(best)}** best{value}, {ev.factor(h, group, nxt, best)} lower than {display_name(nxt)}"
            if cv is not None and best == cv:
                txt += " (no model beats the constant-velocity floor)"
            elif cv is not None and cv != nxt:
                if ev.score(cv, h, group) is not None:
                    if ev.tied(h, group, cv, best):
                        txt += f", not distinguishable from constant velocity ({ev.factor(h, group, cv, best)})"
                    else:
                        txt += f" and {ev.factor(h, group, cv, best)} lower than constant velocity"
            elif cv is not None and cv == nxt:
                txt += " (the next best)"
            parts.append(txt)
        if parts:
            out.append(f"At **{short_horizon(h)}** — " + "; ".join(parts) + ".")
    return out


def ddk_ranks(ev: Evaluation) -> list[str]:
    """2. Where each DDK model ranks per group and horizon, and its factor on the best at the longest horizon."""
    out: list[str] = []
    full, horizons = ev.full, ev.horizons
    for name in [n for n in full if ev.roles[n][0] == "ddk" and len(full) > 1]:
        ranks = {}
        for group in GROUPS:
            rs = []
            for h in horizons:
                names = [n for n, _ in ev.ranked(h, group)]
                # a rank counts the models whose lower error is supported, so a tie shares the better rank
                others = [o for o in names if ev.family(o) != ev.family(name)]
                rs.append(ordinal(1 + sum(ev.better(h, group, o, name) for o in others)) if name in names else "n/a")
            ranks[group] = "/".join(rs)
        txt = (
            f"**{name}** ranks {ranks['positions']} on positions and {ranks['velocities']} on velocities "
            f"of {ev.models} models ({' / '.join(short_horizon(h) for h in horizons)}"
            + ("; models the window intervals do not tell apart share a rank)" if ev.ratios is not None else ")")
        )
        h_last = horizons[-1]
        rk = ev.ranked(h_last, "positions")
        mine = ev.score(name, h_last)
        if rk and mine is not None and rk[0][0] != name:
            best = rk[0][0]
            if ev.tied(h_last, "positions", name, best):
                txt += (
                    f"; at {short_horizon(h_last)} its position error is **not distinguishable** from the best's "
                    f"({display_name(best)}, {ev.factor(h_last, 'positions', name, best)})"
                )
            else:
                txt += f"; at {short_horizon(h_last)} its position error is {ev.factor(h_last, 'positions', name, best)} the best's ({display_name(best)})"
        out.append(txt + ".")
    return out


def subsystems(ev: Evaluation) -> list[str]:
    """3. Each interpretable subsystem's position error as a factor of its full model's, over the horizons."""
    out: list[str] = []
    for sub in [n for n in ev.metrics if ev.roles[n][1] is not None and ev.roles[n][1] in ev.metrics]:
        parent = ev.roles[sub][1]
        assert parent is not None
        rs = [ratio(a, b) for h in ev.horizons if (a := ev.score(sub, h)) is not None and (b := ev.score(parent, h)) is not None]
        if rs:
            span = fmt_factor(rs[0]) if len(rs) == 1 else f"{fmt_factor(min(rs))} to {fmt_factor(max(rs))}"
            out.append(f"The interpretable subsystem **{sub}** (physical states only) has {span} the position error of {parent} over the horizons.")
    return out


def paper_ordering(ev: Evaluation) -> list[str]:
    """4. Whether the paper's ordering on position (DDK and DeepEDMD ahead of WDDK and LRAN) holds, per horizon."""
    front = [n for n in ev.full if ev.roles[n][0] in PAPER_FRONT]
    back = [n for n in ev.full if ev.roles[n][0] in PAPER_BACK]
    claim = "The paper's ordering (DDK and DeepEDMD ahead of WDDK and LRAN on position)"
    if not front or not back:
        missing = [k for k in (*PAPER_FRONT, *PAPER_BACK) if k not in {ev.roles[n][0] for n in ev.full}]
        return [f"{claim} cannot be checked: no {', '.join(missing)} model was evaluated."]
    held: list[tuple[str, tuple[str, float], tuple[str, float]]] = []
    failed: list[tuple[str, tuple[str, float], tuple[str, float]]] = []
    undecided: list[tuple[str, tuple[str, float], tuple[str, float]]] = []
    for h in ev.horizons:
        f = [(n, s) for n in front if (s := ev.score(n, h)) is not None]
        b = [(n, s) for n in back if (s := ev.score(n, h)) is not None]
        if not f or not b:
            continue
        worst_f, best_b = max(f, key=lambda x: x[1]), min(b, key=lambda x: x[1])
        if ev.ratios is None:
            (held if worst_f[1] < best_b[1] else failed).append((h, worst_f, best_b))
            continue
        # Every front model must be supported ahead of every back one; one supported the other way round fails it.
        pairs = [(fa, ba) for fa in f for ba in b]
        reversed_ = [(fa, ba) for fa, ba in pairs if ev.better(h, "positions", ba[0], fa[0])]
        open_ = [(fa, ba) for fa, ba in pairs if not ev.better(h, "positions", fa[0], ba[0])]
        if reversed_:
            failed.append((h, *max(reversed_, key=lambda p: p[0][1] / p[1][1])))
        elif open_:
            undecided.append((h, *max(open_, key=lambda p: p[0][1] / p[1][1])))
        else:
            held.append((h, worst_f, best_b))
    if undecided and not failed:
        h, wf, bb = undecided[-1]
        where = f"holds at {', '.join(short_horizon(x[0]) for x in held)} but " if held else ""
        return [
            f"{claim} {where}is **not distinguishable** at {', '.join(short_horizon(x[0]) for x in undecided)} "
            f"(at {short_horizon(h)}: {bb[0]} {bb[1]:.4g} m against {wf[0]} {wf[1]:.4g} m, "
            f"{ev.factor(h, 'positions', bb[0], wf[0])})."
        ]
    if not held and not failed:
        return [f"{claim} cannot be checked: no finite position errors."]
    if not failed:
        h, wf, bb = held[-1]
        return [
            f"{claim} **holds** at every horizon (at {short_horizon(h)}: {wf[0]} {wf[1]:.4g} m, the worse of them, "
            f"against {bb[0]} {bb[1]:.4g} m, the better of the others)."
        ]
    h, wf, bb = failed[-1]
    where = f"holds at {', '.join(short_horizon(x[0]) for x in held)} but " if held else ""
    return [
        f"{claim} {where}**does not hold** at {', '.join(short_horizon(x[0]) for x in failed)} "
        f"(at {short_horizon(h)}: {bb[0]} {bb[1]:.4g} m is not behind {wf[0]} {wf[1]:.4g} m)."
    ]


def unstable(ev: Evaluation, eigenvalues: Mapping[str, np.ndarray] | None) -> list[str]:
    """5. Learned models with an eigenvalue outside the unit circle, and how their long-horizon error grows."""
    out: list[str] = []
    horizons, metrics = ev.horizons, ev.metrics
    found = []
    for name, mu in (eigenvalues or {}).items():
        mod = np.abs(np.asarray(mu))
        if not mod.size or mod.max() <= 1 + UNSTABLE_TOL:
            continue
        found.append(name)
        n_out, mmax = int((mod > 1 + UNSTABLE_TOL).sum()), float(mod.max())
        txt = f"**{name} is unstable**: {n_out} eigenvalue{'s' if n_out > 1 else ''} with |μ| > 1, max |μ| = {fmt_modulus(mmax)}"
        if horizons:
            steps = round(horizon_seconds(horizons[-1]) / DT)
            txt += f" (a mode grows ×{mmax**steps:.3g} over the {steps} steps of {short_horizon(horizons[-1])})"
        if name in metrics and len(horizons) > 1:
            h0, h1 = horizons[0], horizons[-1]
            a, b = ev.score(name, h0), ev.score(name, h1)
            if b is None:
                txt += f"; its {short_horizon(h1)} predictions are not finite"
            elif a is not None:
                rk = ev.ranked(h1, "positions")
                txt += f"; its position error grows {fmt_factor(ratio(b, a))} from {short_horizon(h0)} to {short_horizon(h1)}"
                best = next(((n, s) for n, s in rk if n != name), None)
                if best is not None:
                    b0 = ev.score(best[0], h0)
                    if b0:
                        txt += f" ({display_name(best[0])}, the best other model: {fmt_factor(ratio(best[1], b0))})"
                    if ev.tied(h1, "positions", name, best[0]):
                        txt += f" and at {short_horizon(h1)} is not distinguishable from {display_name(best[0])}'s ({ev.factor(h1, 'positions', name, best[0])})"
                    else:
                        txt += f" and at {short_horizon(h1)} is {ev.factor(h1, 'positions', name, best[0])} {display_name(best[0])}'s"
        out.append(txt + ".")
    if eigenvalues and not found:
        out.append("No model has an eigenvalue outside the unit circle.")
    return out


def physics_prior(ev: Evaluation) -> list[str]:
    """7. Where a DDK model still loses to the fitted bicycle (the physics prior, a handful of parameters
    that little data already identify): said so, per horizon, group and channel, with the interval that supports it."""
    out: list[str] = []
    prior = next((n for n in ev.full if ev.roles[n][0] == "physics"), None)
    if prior is None:
        return out

    def lost(name: str, keys: Sequence[str]) -> list[str]:
        return [
            f"{key} at {short_horizon(h)} ({ev.factor(h, key, name, prior)})"
            for h in ev.horizons
            for key in keys
            if ev.score(name, h, key) is not None and ev.score(prior, h, key) is not None and ev.better(h, key, prior, name)
        ]

    for name in [n for n in ev.full if ev.roles[n][0] == "ddk" and not n.endswith(LATENT_POSE_SUFFIX)]:
        # a group can tie while one of its channels (or the heading, in no group) is lost: both are named
        groups, channels = lost(name, list(GROUPS)), lost(name, STATE)
        if groups or channels:
            parts = [", ".join(groups)] if groups else []
            if channels:
                parts.append(("channel by channel: " if groups else "") + ", ".join(channels))
            where = "; ".join(parts)
            out.append(
                f"**{name}** still loses to the fitted bicycle (`{prior}`, the physics prior) on {where}: "
                "a handful of physical parameters predicts these better than the network (the Models table says how much data each saw)."
            )
    return out


def non_finite(ev: Evaluation) -> list[str]:
    """6. Models with non-finite errors are named, not silently dropped from the rankings."""
    out = []
    for name in ev.metrics:
        bad = [h for h in ev.horizons if any(rmse_of(ev.metrics, name, h, ch) is None for ch in STATE) and h in ev.metrics[name]]
        if bad:
            out.append(f"**{name}** has non-finite errors at {', '.join(short_horizon(h) for h in bad)} (left out of the rankings there).")
    return out


def automatic_reading(
    metrics: Metrics,
    models: Mapping[str, ModelInfo] | None = None,
    eigenvalues: Mapping[str, np.ndarray] | None = None,
    ratios: Ratios | None = None,
) -> list[str]:
    """Sentences (Markdown) read off the metrics: who wins where, by what factor, where DDK ranks,
    whether the paper's ordering holds, and what the unstable models do.

    metrics: evaluate's metrics.json (model -> '2s' -> channel -> {'rmse', ...});
    models: evaluate's summary.json `models` (kinds, subsystem flags); eigenvalues: name -> mu;
    ratios: evaluate's ratios.json (the paired intervals; None: the factors stand alone, as before it).
    """
    ev = Evaluation.of(metrics, models, ratios)
    return [*winners(ev), *ddk_ranks(ev), *subsystems(ev), *paper_ordering(ev), *physics_prior(ev), *unstable(ev, eigenvalues), *non_finite(ev)]
