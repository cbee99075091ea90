"""How much of a tracking error a reference's own measurement noise makes (a floor per Table IX column), and
the references with it smoothed away.

A test window's reference is a logged drive, and its states carry the INS's and the ESC's noise, which no
car follows: a car that drove the true trajectory exactly would still score the noise's mean |.| against
the reference (docs/2026-12-24-tracking-cells.md: on the default run the two test windows alone put mean
v_y at 0.0085 m/s, the paper's DDK-MPC row 0.009). A real recording has no truth, so the floor is estimated
from the reference alone: the residual of a Savitzky-Golay smoothing (cubic over 0.5 s, far slower than
the 50 Hz noise and faster than the manoeuvres), whose white-noise part has variance sigma^2 (1 - h0) in the
interior (h0 the filter's centre weight: the fit is a projection), so

    floor_c = mean |e_c| / sqrt(1 - h0)        (vx, vy, yaw rate, yaw; interior samples only)
    floor_p2p = mean |(e_x, e_y)| / sqrt(1 - h0),   floor_lateral = mean over x, y of mean |e| / sqrt(1 - h0)

(the lateral error is one component of a 2-D noise, P2P its length). A manoeuvre faster than the window
leaks into e and raises the estimate; a reference driven on the plant (the hand-made course) has no noise
and a floor near 0.

`smooth` is that fit itself: the track stage gives the controllers (and scores them against) the logged
references smoothed so (track.reference_smoothing_s), as a planner hands a controller a smooth trajectory:
a car cannot follow 50 Hz noise, and an MPC that tries steers at it. On the default run's two test windows
it leaves 0.0048 m/s mean |v_y| from the simulator's true drive, of the log's 0.0141 / 0.0114
(docs/2026-12-24-smoothed-references.md).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_coeffs, savgol_filter

WINDOW_S = 0.5
ORDER = 3


def _window(states: np.ndarray, dt: float, window_s: float, order: int) -> tuple[np.ndarray, int]:
    """The states as floats, checked (T, 6), and the fit's window in samples (odd, more than `order`)."""
    s = np.asarray(states, dtype=np.float64)
    n = int(round(window_s / dt)) | 1  # an odd number of samples
    if s.ndim != 2 or s.shape[1] != 6:
        raise ValueError(f"reference states must be (T, 6), got {s.shape}")
    if n <= order:
        raise ValueError(f"a {window_s} s window holds {n} sample(s) of {dt} s: a fit of order {order} needs more than {order}")
    return s, n


def _fit(s: np.ndarray, n: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """(the states with yaw unwrapped, their Savitzky-Golay fit over n samples; the edges: the polynomial fitted
    to the first / last window)."""
    unwrapped = s.copy()
    unwrapped[:, 2] = np.unwrap(s[:, 2])
    return unwrapped, savgol_filter(unwrapped, n, order, axis=0, mode="interp")


def smooth(states: np.ndarray, dt: float, window_s: float = WINDOW_S, order: int = ORDER) -> np.ndarray:
    """The states (T, 6) (x, y, yaw, vx, vy, yaw rate) one dt apart through the Savitzky-Golay fit of `order` over
    `window_s`, yaw on its own branch (unwrapped for the fit, each sample's 2 pi offset put back). A polynomial of
    degree <= order passes unchanged. ValueError for fewer samples than the window, or a window too short for
    the order."""
    s, n = _window(states, dt, window_s, order)
    if len(s) < n:
        raise ValueError(f"a reference of {len(s)} samples is shorter than the {window_s} s smoothing window ({n} samples)")
    unwrapped, out = _fit(s, n, order)
    out[:, 2] += s[:, 2] - unwrapped[:, 2]
    return out


def noise_floor(states: np.ndarray, dt: float, window_s: float = WINDOW_S, order: int = ORDER) -> dict[str, float] | None:
    """The floor of each Table IX column (COLUMNS) for a reference's states (T, 6) (x, y, yaw, vx, vy, yaw
    rate) one dt apart; None for a reference shorter than two windows (its noise cannot be told from its
    motion there: not a floor of 0)."""
    s, n = _window(states, dt, window_s, order)
    if len(s) < 2 * n:
        return None
    unwrapped, fit = _fit(s, n, order)
    e = (unwrapped - fit)[n // 2 : len(s) - n // 2]  # the interior: the edges fit otherwise
    scale = 1.0 / np.sqrt(1.0 - savgol_coeffs(n, order)[n // 2])
    a = np.abs(e) * scale
    return {
        "p2p": float(np.mean(np.hypot(e[:, 0], e[:, 1])) * scale),
        "lateral": float(np.mean(a[:, :2])),
        "yaw": float(np.mean(a[:, 2])),
        "vx": float(np.mean(a[:, 3])),
        "vy": float(np.mean(a[:, 4])),
        "yaw_rate": float(np.mean(a[:, 5])),
    }
