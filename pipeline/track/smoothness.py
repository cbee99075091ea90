"""How smoothly a controller drives: the rate and the high-frequency share of each control signal.

Position errors hide a steering that chatters (a 6 Hz oscillation of a few hundredths of a
radian moves the car by millimetres); the passengers feel it. Per run and control:

    rate RMS   sqrt(mean((du/dt)^2)), du/dt the first difference over the control step
    HF share   the share of the signal's power above `HF_CUTOFF_HZ`: a plain rfft of the linearly
               detrended signal (scipy.signal.detrend), |X_f|^2 summed over f > cutoff divided by
               the sum over f > 0. Detrended so that a ramp's or an offset's power (the manoeuvre
               itself) does not count; no window and no averaging (Welch), so a pure sine on a bin
               gives exactly 1 or 0, and a run of any length (a diverged one is short) has a value.

The cutoff (issue 21's): the references' own logged steering has little power above it, a
controller's chatter (about 6 Hz at 50 Hz control) lies well above it.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import detrend

HF_CUTOFF_HZ = 2.0
CONTROLS = ("steer", "pedal")  # the columns of a trace's controls
METRICS = tuple(f"{c}_{k}" for c in CONTROLS for k in ("rate_rms", "hf"))  # per run, in this order


def rate_rms(u: np.ndarray, dt: float) -> float:
    """RMS of the first difference of u (T,) over dt: units of u per second; 0 for fewer than 2 samples."""
    u = np.asarray(u, dtype=np.float64)
    if len(u) < 2:
        return 0.0
    return float(np.sqrt(np.mean((np.diff(u) / dt) ** 2)))


def high_frequency_fraction(u: np.ndarray, dt: float, cutoff_hz: float = HF_CUTOFF_HZ) -> float:
    """Share in [0, 1] of the detrended u's (T,) power above cutoff_hz (module docstring); 0 where it has no power."""
    u = np.asarray(u, dtype=np.float64)
    if len(u) < 3:
        return 0.0
    power = np.abs(np.fft.rfft(detrend(u))) ** 2
    f = np.fft.rfftfreq(len(u), dt)
    total = power[f > 0].sum()
    if not total > 1e-24 * max(len(u), 1):  # a constant or a straight ramp: nothing oscillates
        return 0.0
    return float(power[f > cutoff_hz].sum() / total)


def smoothness(controls: np.ndarray, dt: float) -> dict[str, float]:
    """The METRICS of one run's controls (T, 2) (steering wheel [rad], signed pedal)."""
    controls = np.asarray(controls, dtype=np.float64).reshape(-1, len(CONTROLS))
    out = {}
    for i, c in enumerate(CONTROLS):
        out[f"{c}_rate_rms"] = rate_rms(controls[:, i], dt)
        out[f"{c}_hf"] = high_frequency_fraction(controls[:, i], dt)
    return out
