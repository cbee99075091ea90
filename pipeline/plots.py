"""PNG figures: RMSE against horizon, error per step from step 0, predicted vs true windows, eigenvalues, closed-loop tracking paths, errors and controls.

Figures are built as `matplotlib.figure.Figure` objects rendered by the Agg
canvas, never through pyplot's global state, so they work headless and in
worker processes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pipeline.channels import DT, STATE, UNITS

LABELS: dict[str, str] = {
    "x": r"$x$",
    "y": r"$y$",
    "yaw": r"$\psi$",
    "vx": r"$v_x$",
    "vy": r"$v_y$",
    "yaw_rate": r"$\dot\psi$",
}


def channel_label(ch: str) -> str:
    return f"{LABELS.get(ch, ch)} [{UNITS[ch]}]"


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


# Smallest half-range of a predicted-vs-true panel per channel, so a nearly constant true signal
# does not zoom in on noise; a prediction far outside the truth is clipped, not allowed to squash it.
MIN_SPAN = {"x": 2.0, "y": 2.0, "yaw": 0.1, "vx": 1.0, "vy": 0.2, "yaw_rate": 0.1}


def _style(name: str) -> dict:
    # the constant-velocity floor is the reference line every model should beat
    return {"color": "0.45", "ls": ":", "lw": 1.6} if name == "constant_velocity" else {"lw": 1.4}


def rmse_vs_horizon(curves: Mapping[str, np.ndarray], dt: float, marks: Sequence[int], path: Path) -> None:
    """One panel per channel: RMSE at horizon H (curves[name]: (H_max, 6), H = 1..H_max) against H*dt.

    Log scale: the models' errors span orders of magnitude (a diverging model would flatten the others).
    """
    fig = Figure(figsize=(12, 7), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    handles = []
    for j, (ax, ch) in enumerate(zip(axes, STATE)):
        for name, curve in curves.items():
            t = dt * np.arange(1, len(curve) + 1)
            y = np.where(curve[:, j] > 0, curve[:, j], np.nan)  # log axis: a zero error (step 0) is not drawn
            (line,) = ax.plot(t, y, label=name, **_style(name))
            hs = [h for h in marks if h <= len(curve)]
            ax.plot([dt * h for h in hs], [y[h - 1] for h in hs], "o", color=line.get_color(), ms=4)
            if j == 0:
                handles.append(line)
        ax.set_yscale("log")
        ax.set_xlabel("horizon [s]")
        ax.set_ylabel(f"RMSE {channel_label(ch)}")
        ax.grid(alpha=0.3, which="both")
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 6), fontsize=9)
    fig.suptitle("Open-loop prediction RMSE against horizon (log scale; dots at the reported horizons)")
    _save(fig, path)


def step_error(curves: Mapping[str, np.ndarray], dt: float, path: Path, seconds: float = 2.0) -> None:
    """One panel per channel: the RMSE over windows at each prediction step k = 0, 1, .. (curves[name]:
    (H_max + 1, 6), step 0 first) over the first `seconds`, so a read-out's floor at step 0 is seen at once.

    Symmetric-log scale, linear below the smallest step-1 error: an exact step 0 (error 0) sits on the
    axis' 0, a floor is a curve that starts above it.
    """
    fig = Figure(figsize=(12, 7), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    handles = []
    k = int(round(seconds / dt)) + 1
    for j, (ax, ch) in enumerate(zip(axes, STATE)):
        firsts = [c[1, j] for c in curves.values() if len(c) > 1 and np.isfinite(c[1, j]) and c[1, j] > 0]
        for name, curve in curves.items():
            y = curve[:k, j]
            (line,) = ax.plot(dt * np.arange(len(y)), y, label=name, **_style(name))
            ax.plot([0.0], [y[0]], "o", color=line.get_color(), ms=4)
            if j == 0:
                handles.append(line)
        ax.set_yscale("symlog", linthresh=min(firsts) if firsts else 1e-6)
        ax.set_ylim(bottom=0.0)
        ax.set_xlabel("prediction step [s]")
        ax.set_ylabel(f"RMSE {channel_label(ch)}")
        ax.grid(alpha=0.3, which="both")
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 6), fontsize=9)
    fig.suptitle(f"Open-loop error at each prediction step, from step 0 = the current state read back (first {seconds:g} s; dots at step 0)")
    _save(fig, path)


def _limits(true: np.ndarray, min_span: float) -> tuple[float, float]:
    lo, hi = float(np.nanmin(true)), float(np.nanmax(true))
    pad = max(hi - lo, min_span)
    return lo - pad, hi + pad


def window_prediction(t: np.ndarray, true: np.ndarray, preds: Mapping[str, np.ndarray], path: Path, title: str = "") -> None:
    """Predicted against true states of one window (vehicle frame): x-y path plus each channel over time."""
    fig = Figure(figsize=(14, 7), layout="constrained")
    grid = fig.add_gridspec(2, 4)
    ax_xy = fig.add_subplot(grid[:, 0])
    ax_xy.plot(true[:, 0], true[:, 1], "k-", lw=2, label="true")
    for name, p in preds.items():
        ax_xy.plot(p[:, 0], p[:, 1], "--", lw=1.3, label=name)
    ax_xy.plot(true[0, 0], true[0, 1], "ko", ms=5)
    # the x-y view keeps the truth's scale (equal aspect): a diverging prediction leaves the frame
    (x0, x1), (y0, y1) = _limits(true[:, 0], MIN_SPAN["x"]), _limits(true[:, 1], MIN_SPAN["y"])
    half = max(x1 - x0, y1 - y0) / 2
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    ax_xy.set_xlim(cx - half, cx + half)
    ax_xy.set_ylim(cy - half, cy + half)
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel(channel_label("x"))
    ax_xy.set_ylabel(channel_label("y"))
    ax_xy.grid(alpha=0.3)
    ax_xy.legend(fontsize=8)
    clipped = set()
    for j, ch in enumerate(STATE):
        ax = fig.add_subplot(grid[j // 3, 1 + j % 3])
        ax.plot(t, true[:, j], "k-", lw=1.8)
        lo, hi = _limits(true[:, j], MIN_SPAN[ch])
        out = False
        for name, p in preds.items():
            ax.plot(t, p[:, j], "--", lw=1.2)
            if np.any(~np.isfinite(p[:, j]) | (p[:, j] < lo) | (p[:, j] > hi)):
                out = True
                clipped.add(name)
        ax.set_ylim(lo, hi)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(channel_label(ch) + (" (clipped)" if out else ""))
        ax.grid(alpha=0.3)
    note = f"; leaves the frame: {', '.join(sorted(clipped))}" if clipped else ""
    fig.suptitle(title + note)
    _save(fig, path)


def eigenvalues(eigs: Mapping[str, np.ndarray], path: Path) -> None:
    """Each model's eigenvalues in the complex plane with the unit circle; outside it is unstable."""
    k = len(eigs)
    fig = Figure(figsize=(4.2 * k, 4.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, k))
    th = np.linspace(0, 2 * np.pi, 3601)
    for ax, (name, mu) in zip(axes, eigs.items()):
        mu = np.asarray(mu, dtype=np.complex128)
        ax.plot(np.cos(th), np.sin(th), "k-", lw=0.8)
        out = np.abs(mu) > 1
        ax.plot(mu.real[~out], mu.imag[~out], "o", ms=5, label=r"$|\mu| \leq 1$")
        if out.any():
            ax.plot(mu.real[out], mu.imag[out], "rx", ms=7, label=r"$|\mu| > 1$ (unstable)")
        lim = max(1.1, float(np.abs(mu).max(initial=0)) * 1.05)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel(r"Re $\mu$")
        ax.set_ylabel(r"Im $\mu$")
        near = mu[np.abs(mu) > 0.8]
        zoom = bool(near.size) and np.ptp(near.real) < 0.5 and np.ptp(near.imag) < 0.5
        ax.set_title(name + (r" (inset: $|\mu| > 0.8$)" if zoom else ""))
        if zoom:
            # Discrete-time eigenvalues of a 20 ms model crowd near 1: zoom on the slow ones
            # (|mu| > 0.8) with the unit circle, so a mode just outside it is visible.
            pad = max(0.01, 0.15 * max(np.ptp(near.real), np.ptp(near.imag)))
            ins = ax.inset_axes([0.06, 0.56, 0.4, 0.4])
            ins.plot(np.cos(th), np.sin(th), "k-", lw=0.8)
            ins.plot(mu.real[~out], mu.imag[~out], "o", ms=4)
            ins.plot(mu.real[out], mu.imag[out], "rx", ms=6)
            ins.set_xlim(near.real.min() - pad, max(near.real.max(), 1.0) + pad)
            ins.set_ylim(near.imag.min() - pad, near.imag.max() + pad)
            ins.tick_params(labelsize=6)
            ins.grid(alpha=0.3)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    _save(fig, path)


# ---------------------------------------------------------------- closed-loop tracking

TRACK_ERRORS = ("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate")
TrackRun = tuple[str, np.ndarray, Mapping[str, np.ndarray]]  # (label, states (T, 6), error series by name)


def track_path(reference: np.ndarray, runs: Sequence[TrackRun], path: Path) -> None:
    """The reference path (x-y, equal aspect) and every controller's driven path."""
    fig = Figure(figsize=(7, 6))
    ax = fig.subplots()
    ax.plot(reference[:, 0], reference[:, 1], "k-", lw=2, label="reference")
    ax.plot(reference[0, 0], reference[0, 1], "ko")
    for label, states, _ in runs:
        ax.plot(states[:, 0], states[:, 1], lw=1, label=label)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)


# A run whose P2P error passes this has left the reference (the paper's DDK-MPC peaks at 0.37 m): the
# errors panel marks where, and draws it only up to there, so its hundreds of metres do not flatten the rest.
DIVERGED_P2P_M = 2.0


def diverged_at(errs: Mapping[str, np.ndarray], threshold: float = DIVERGED_P2P_M) -> int | None:
    """The first step whose P2P error exceeds `threshold` [m], None where the run stays bounded."""
    over = np.flatnonzero(np.asarray(errs["p2p"]) > threshold)
    return int(over[0]) if over.size else None


def track_errors(reference: np.ndarray, runs: Sequence[TrackRun], path: Path, dt: float = DT) -> None:
    """Each tracking error over time (one panel per error), one line per controller and horizon; the axes
    are scaled to the runs that stay bounded, a diverged run is drawn up to its divergence and marked there."""
    fig = Figure(figsize=(8, 12))
    axes = fig.subplots(len(TRACK_ERRORS), 1, sharex=True)
    gone = []
    for label, states, errs in runs:
        t = np.arange(len(states)) * dt
        k = diverged_at(errs)
        end = len(t) if k is None else k + 1
        for ax, name in zip(axes, TRACK_ERRORS):
            (line,) = ax.plot(t[:end], errs[name][:end], lw=0.8, label=label if k is None else f"{label}: diverged at t = {t[k]:.1f} s")
            if k is not None:
                ax.axvline(t[k], color=line.get_color(), ls="--", lw=0.8)
            ax.set_ylabel(name)
        if k is not None:
            gone.append(label)
    bounded = [errs for _, _, errs in runs if diverged_at(errs) is None]
    for ax, name in zip(axes, TRACK_ERRORS):
        if bounded:  # the bounded runs set the scale; a diverged one leaves the panel at its mark
            top = max(float(np.max(e[name])) for e in bounded)
            ax.set_ylim(0.0, 1.05 * top if top > 0 else 1.0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if gone:
        axes[0].set_title(f"diverged (P2P > {DIVERGED_P2P_M:g} m), drawn up to there: {', '.join(gone)}", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    _save(fig, path)


TrackControls = tuple[str, np.ndarray, int | None]  # (label, controls (T - 1, 2), step it diverged at or None)


def track_controls(reference_controls: np.ndarray, runs: Sequence[TrackControls], path: Path, dt: float = DT) -> None:
    """Steering wheel and pedal over time: every controller's against the reference's own logged controls
    (black); a diverged run is drawn up to its divergence, so the panel keeps the bounded runs' scale."""
    fig = Figure(figsize=(8, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("steering wheel [rad]", "pedal [1]"))):
        if len(reference_controls):
            ax.plot(np.arange(len(reference_controls)) * dt, reference_controls[:, i], "k-", lw=1.6, label="reference (logged)")
        for label, u, k in runs:
            end = len(u) if k is None else min(k + 1, len(u))
            ax.plot(np.arange(end) * dt, u[:end, i], lw=0.8, label=label if k is None else f"{label} (to divergence)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    _save(fig, path)
