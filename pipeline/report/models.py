"""The report's model sections: eigenvalues of the linear latent models, the Models table and the
pose read-out each model used at each horizon."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from pipeline.artifacts.models import ModelSummary
from pipeline.report.findings import CONSTANT_VELOCITY, PAPER_BACK, PAPER_FRONT, UNSTABLE_TOL
from pipeline.report.markdown import esc, fmt, fmt_count, fmt_modulus, markdown_table

TOP_MODULI = 8  # eigenvalue moduli listed per model (the rest counted)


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


def models_table(infos: Mapping[str, ModelSummary], eigs: Mapping[str, np.ndarray], evaluated: Sequence[str]) -> str:
    """One row per model folder: kind, size, training budget and outcome, stability."""
    ref = next((i for i in infos.values() if i.kind == "ddk"), None)
    rows = []
    for name, i in infos.items():
        kind = i.kind + (f", {i.lifted} lifted" if i.lifted else "")
        if i.steps is not None or i.epochs is not None:
            budget = f"{fmt_count(i.steps) if i.steps is not None else '?'} / {fmt(i.epochs)}"
        elif i.samples is not None:
            budget = f"least squares, {fmt_count(i.samples)} samples"
        else:
            budget = "no fit" if i.kind == CONSTANT_VELOCITY else "–"
        stopped = i.stopped_by or "–"
        if i.stopped_by and i.best_epoch is not None:
            stopped += f" (best epoch {i.best_epoch})"
        mu = eigs.get(name)
        mmax = float(np.abs(mu).max()) if mu is not None and len(mu) else None
        notes = []
        if ref is not None and i is not ref and i.epochs is not None and ref.epochs is not None and i.epochs != ref.epochs:
            notes.append(f"{'fewer' if i.epochs < ref.epochs else 'more'} epochs than ddk ({i.epochs} vs {ref.epochs})")
        if i.stopped_by == "diverged":
            notes.append("**training diverged**")
        elif i.stopped_by == "max_minutes":
            notes.append("wall-clock cap (not bit-reproducible)")
        if mmax is not None and mmax > 1 + UNSTABLE_TOL:
            notes.append("**unstable (\\|μ\\| > 1)**")
        if i.plausibility is not None and not i.plausibility.ok:
            notes += [f"**{esc(w)}**" for w in i.plausibility.warnings] or ["**implausible fit**"]
        if i.pose == "kinematic":
            pc = i.pose_choice
            rmse = pc.position_rmse_m if pc is not None else None
            chosen = f", chosen on the validation windows (position RMSE {rmse['kinematic']:.3g} m, latent {rmse['latent']:.3g} m)" if rmse else ""
            notes.append(f"pose integrated from the predicted velocities{chosen}; `{name}-latent_pose`: the same model with the pose read from z")
        elif i.pose_weights is not None:
            rmse = i.pose_choice.position_rmse_m if i.pose_choice is not None else None
            val = (
                # the per-step figure is in-sample: the weights were fitted on these windows, the two read-outs were not
                f" (position RMSE on the validation windows the weights were fitted on: {rmse['per_step']:.3g} m,"
                f" kinematic {rmse['kinematic']:.3g} m, latent {rmse['latent']:.3g} m)"
                if rmse and "per_step" in rmse
                else ""
            )
            notes.append(f"pose read-out chosen per horizon step{val}: see Pose read-out per horizon; `{name}-latent_pose`: the pose read from z")
        elif i.pose_choice is not None and i.pose_choice.chosen == "latent":
            rmse = i.pose_choice.position_rmse_m
            why = f"position RMSE {rmse['latent']:.3g} m against kinematic {rmse['kinematic']:.3g} m" if rmse else (i.pose_choice.reason or "")
            notes.append(f"pose read from z, chosen on the validation windows ({esc(why)})")
        if any(t > 0 for t in i.input_lag_s):
            lags = ", ".join(f"{t * 1e3:.0f} ms" for t in i.input_lag_s)
            notes.append(f"inputs: the commands through the actuators' first-order lags ({lags}; model.input_lag_s)")
        if i.coordinates == "curvature":
            at = f", weighted as the v_y and yaw rate they make at {fmt(i.coordinate_speed)} m/s" if i.coordinate_speed else ""
            notes.append(
                f"lateral states in curvature coordinates (β = v_y / max(v_x, 1 m/s), κ = yaw rate / max(v_x, 1 m/s){at}; model.coordinates)"
            )
        if i.members:
            below = f": less than {fmt(i.members_below_minutes)} min of training data" if i.members_below_minutes is not None else ""
            notes.append(
                f"the mean of {len(i.members)} trainings (seeds {', '.join(map(str, i.members))}{below}; train.members), "
                "one linear model with their latents side by side; time, budget and loss of this row are the first's, max \\|μ\\| all members'"
            )
        if i.train_minutes is not None:
            ps = i.physics_start or {}
            start = "; state block started at the fitted bicycle's linearisation" if ps.get("used") else ""
            if ps.get("used") and ps.get("pull_weight"):
                start += f", pulled towards it (weight {fmt(ps['pull_weight'])})"
            windows = f", {fmt_count(i.train_windows)} windows" if i.train_windows is not None else ""
            notes.append(f"trained on {i.train_minutes:.1f} min of data{windows}{start}")
        if name not in evaluated:
            notes.append("not in this evaluation")
        rows.append(
            [
                esc(name),
                esc(kind),
                fmt_count(i.parameters) if i.parameters is not None else "–",
                f"{i.seconds:.1f}" if i.seconds is not None else "–",
                budget,
                esc(stopped),
                fmt(i.best_val_loss) if i.best_val_loss is not None else "–",
                (f"**{fmt_modulus(mmax)}**" if mmax > 1 + UNSTABLE_TOL else fmt_modulus(mmax)) if mmax is not None else "–",
                "; ".join(notes) or "–",
            ]
        )
    headers = ["model", "kind", "parameters", "training time [s]", "steps / epochs", "stopped by", "best val loss", "max \\|μ\\|", "note"]
    return markdown_table(headers, rows)


# ---------------------------------------------------------------- pose read-out per horizon

DT = 0.02  # s per step (DESIGN.md's grid), for the steps a switch happens at
# How the baselines get their pose: none has a read-out to choose (issue 26 item 5: the comparison says so)
BASELINE_POSE = {
    "physics": "kinematic: its own predicted velocities integrated (the bicycle's x' = vx cos(yaw) - vy sin(yaw), ...)",
    "constant_velocity": "kinematic: the arc its constant velocities drive",
    "edmdc": "direct: read linearly from the lifted state like every state",
}


def _weight_cell(w: float) -> str:
    return "kinematic" if w == 1.0 else "latent" if w == 0.0 else f"blend, kinematic weight {w:.2f}"


def _pose_cells(i: ModelSummary, steps: Sequence[int]) -> tuple[list[str], str]:
    """A model's read-out at each horizon's last step, and where its per-step choice switches (and the velocity scale its
    kinematic pose integrates with, where one was fitted)."""
    cells, how = _pose_cells_unscaled(i, steps)
    if i.pose_scale is not None:
        sx, sy = i.pose_scale
        how += f"; kinematic pose with the velocities scaled by s_x {sx:.4f}, s_y {sy:.4f} (fitted)"
    elif i.pose_scale_not_fitted:
        how += f"; no velocity scale fitted ({i.pose_scale_not_fitted})"
    return cells, how


def _pose_cells_unscaled(i: ModelSummary, steps: Sequence[int]) -> tuple[list[str], str]:
    if i.pose_weights is not None:
        w = np.asarray(i.pose_weights, dtype=np.float64)
        cells = [_weight_cell(float(w[min(h, len(w) - 1)])) for h in steps]
        hard = bool(np.all((w == 0.0) | (w == 1.0)))
        if hard:
            at = [k for k in range(2, len(w)) if w[k] != w[k - 1]]
            where = ", ".join(f"{k * DT:g} s to {_weight_cell(float(w[k]))}" for k in at[:6]) + (f" … {len(at) - 6} more" if len(at) > 6 else "")
            return (
                cells,
                f"chosen per step on the validation windows; switches at {where}" if at else "chosen per step on the validation windows; no switch",
            )
        inner = w[1:]  # inner[j]: the weight of step j + 1
        latent = inner < 0.5
        if latent.all():
            tilt = "latent-leaning (w < 0.5) at every step"
        elif not latent.any():
            tilt = "kinematic-leaning (w >= 0.5) at every step"
        else:  # the stretches of steps that lean latent, in seconds
            edges = np.flatnonzero(np.diff(np.concatenate([[0], latent.astype(np.int8), [0]])))
            runs = [(a + 1, b) for a, b in zip(edges[::2], edges[1::2])]  # steps a+1 .. b lean latent
            spans = ", ".join(f"{a * DT:g} s" if a == b else f"{a * DT:g}-{b * DT:g} s" for a, b in runs[:4])
            more = f" and {len(runs) - 4} more stretches" if len(runs) > 4 else ""
            tilt = f"leans latent (w < 0.5) over {spans}{more}, kinematic elsewhere"
        return cells, f"blended per step, weights fitted on the validation windows: kinematic weight {inner.min():.2f} to {inner.max():.2f}, {tilt}"
    if i.pose in ("kinematic", "latent"):
        # the comparison variants keep the paper's pose whatever model.pose says (ddk.model_config.variant_config)
        fixed = "fixed by model.pose" if i.kind == "ddk" else "the paper's, fixed by the variant"
        how = "chosen on the validation windows for every step" if i.pose_choice is not None else fixed
        return [i.pose] * len(steps), how
    if i.pose == "auto":  # a file without weights predicts with the latent pose (ddk.model.KoopmanPredictor)
        return ["latent"] * len(steps), "model.pose auto without fitted weights: read from z"
    if i.pose is None and i.kind in (*PAPER_FRONT, *PAPER_BACK, "ddk_paper"):  # as ddk.model.load reads such a file
        return ["latent"] * len(steps), "a model file from before pose read-outs: read from z"
    if i.kind in BASELINE_POSE:
        kind, how = BASELINE_POSE[i.kind].split(": ", 1)
        return [kind] * len(steps), how
    return ["–"] * len(steps), "–"


def pose_section(infos: Mapping[str, ModelSummary], horizons: Mapping[str, int]) -> str:
    """Which pose read-out each model used at each horizon (at its last step) and, for a per-step read-out, where it
    switches: a model scored on x and y beside another reads its pose from somewhere, and the comparison says where."""
    keys, steps = list(horizons), list(horizons.values())
    rows = []
    for name, i in infos.items():
        cells, how = _pose_cells(i, steps)
        rows.append([esc(name), *cells, esc(how)])
    intro = (
        "A Koopman model's pose at step i is the kinematic one (its predicted velocities integrated from the current pose), "
        "the latent one (read from z), or a blend with a weight per step fitted on the validation windows (model.pose auto); "
        "`<model>-latent_pose` is always the latent one. The baselines have no choice. Each cell is the read-out at the horizon's last step.\n"
    )
    return intro + "\n" + markdown_table(["model", *keys, "how"], rows)
