"""A log's yaw-rate and lateral-velocity biases, fitted against its own pose (`episodes.sensor_biases`).

On a real car the yaw rate comes from the ESC's gyro, whose zero point is off by a few mrad/s and changes
from drive to drive, and the lateral velocity from an estimator with an offset of its own (a mounting angle,
a road camber), while the INS's heading and position do not carry them. Integrated, a bias of 3 mrad/s
turns the heading 6 mrad in 2 s, and a vy offset of 0.02 m/s moves the car 4 cm sideways in 2 s: a model
that integrates its velocities kinematically (DDK's kinematic pose, the fitted bicycle) drifts by both, and
no model can learn them from the data, since they change sign between drives. Both are seen in the
log itself, over windows of `WINDOW_S` inside its gap-free runs:

- the yaw-rate bias: the integrated yaw rate (trapezoidal) less the heading's change, over the windows'
  total time: b_r = sum_w (int r dt - dyaw) / sum_w T_w;
- the vy bias: the position's change against the logged velocities turned by the logged heading (a biased
  gyro does not turn it), dp = s_x int R(yaw)[vx, 0] + s_y int R(yaw)[0, vy] + c int R(yaw)[0, 1], linear
  least squares over the windows' x and y; a logged vy = g vy_true + b has s_y = 1 / g and c = -b / g, so
  b = -c / s_y. The scales are reported, not applied: the pose's velocity scale is a model's
  (`train.pose_scale`), fitted on its own predictions.

Windows do not overlap, so the standard errors (from the spread of the windows' yaw-rate estimates; from
the position fit's residual and the delta method) are honest. x/y must be the reference point's (a lever
arm stated in the profile, or fitted there with `position_lever_arm: auto`): an arm left in them turns
with the heading and is not a velocity's. A log with fewer than `MIN_WINDOWS` windows, or whose position
fit cannot tell the offset from the scale, keeps its values as logged, with the reason in the report; so
does one whose windows disagree by more than sensor noise (`MAX_YAW_RATE_SE`, `MAX_VY_SE`: a position jump or
a clock slip would otherwise become a correction of every row).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.channels import DT

WINDOW_S = 2.0  # [s] short: the heading and the velocities' scale errors drift little over one
MIN_WINDOWS = 15  # 30 s of gap-free driving: below it the log keeps its values (reason in the report)
# The largest standard errors a fit may have for the stage to apply it: beyond them the windows disagree by more than
# sensor noise (a position jump, a clock slip, a heading glitch), and a correction made of that would move every row of
# the log. A drive of the synthetic SUV fits to 5e-5 rad/s and 0.0015 m/s (docs/2026-12-24-sensor-biases.md).
MAX_YAW_RATE_SE = 5e-4  # [rad/s]
MAX_VY_SE = 0.005  # [m/s]


@dataclass(frozen=True)
class Biases:
    """One log's fitted biases, and what they were fitted on."""

    yaw_rate: float  # [rad/s] subtracted from the logged yaw rate
    yaw_rate_se: float
    vy: float  # [m/s] subtracted from the logged vy
    vy_se: float
    vx_scale: float  # the position fit's s_x, s_y: reported, not applied
    vy_scale: float
    residual_m: float  # RMS residual of the position fit, per coordinate and window
    windows: int

    def to_dict(self) -> dict[str, float | int]:
        return {
            "yaw_rate_rad_s": self.yaw_rate,
            "yaw_rate_se": self.yaw_rate_se,
            "vy_m_s": self.vy,
            "vy_se": self.vy_se,
            "vx_scale_seen": self.vx_scale,
            "vy_scale_seen": self.vy_scale,
            "residual_m": self.residual_m,
            "windows": self.windows,
        }


class NotFitted(ValueError):
    """Too little of the log, a fit that cannot tell the offset apart, or windows that disagree: the log keeps its values."""


def _integral(f: np.ndarray, a: int, b: int) -> np.ndarray:
    """The trapezoidal integral of rows a..b of f (rows, ...) on the 20 ms grid."""
    return DT * (0.5 * (f[a] + f[b]) + f[a + 1 : b].sum(axis=0))


def estimate(runs: Sequence[np.ndarray], window_s: float = WINDOW_S, min_windows: int = MIN_WINDOWS) -> Biases:
    """The biases of one log's gap-free runs, each (T, 6) as (x, y, yaw, vx, vy, yaw_rate), rows 20 ms apart."""
    steps = round(window_s / DT)
    e_r, rows, lhs = [], [], []
    for run in runs:
        s = np.asarray(run, dtype=np.float64)
        yaw = s[:, 2]
        c, sn = np.cos(yaw), np.sin(yaw)
        f = np.stack([s[:, 3] * c, s[:, 3] * sn, -s[:, 4] * sn, s[:, 4] * c, -sn, c, s[:, 5]], axis=1)
        for a in range(0, len(s) - steps, steps):
            b = a + steps
            i = _integral(f, a, b)
            e_r.append(i[6] - (yaw[b] - yaw[a]))
            rows += [[i[0], i[2], i[4]], [i[1], i[3], i[5]]]
            lhs += [s[b, 0] - s[a, 0], s[b, 1] - s[a, 1]]
    n = len(e_r)
    if n < min_windows:
        raise NotFitted(f"{n} windows of {window_s:g} s in its gap-free runs, fewer than {min_windows}")
    e, T = np.asarray(e_r), np.full(n, steps * DT)  # every window is `steps` long
    b_r = float(e.sum() / T.sum())
    se_r = float(np.std(e / T, ddof=1) / np.sqrt(n))
    A, y = np.asarray(rows), np.asarray(lhs)
    gram = A.T @ A
    if not np.all(np.isfinite(gram)) or np.linalg.cond(gram) > 1e10:
        raise NotFitted("its position fit cannot tell the vy offset from the velocities' scales (no lateral motion?)")
    p = np.linalg.solve(gram, A.T @ y)
    res = y - A @ p
    sigma2 = float(res @ res) / max(1, len(y) - 3)
    cov = sigma2 * np.linalg.inv(gram)
    sx, sy, cc = (float(v) for v in p)
    if not sy > 0.0:
        raise NotFitted(f"its position fit gives a vy scale of {sy:.3g}, not positive")
    b_vy = -cc / sy
    grad = np.array([0.0, cc / sy**2, -1.0 / sy])  # d b / d (s_x, s_y, c)
    se_vy = float(np.sqrt(max(0.0, grad @ cov @ grad)))
    if se_r > MAX_YAW_RATE_SE or se_vy > MAX_VY_SE:
        raise NotFitted(
            f"its windows disagree by more than sensor noise (standard errors {se_r:.2g} rad/s and {se_vy:.2g} m/s, "
            f"above {MAX_YAW_RATE_SE:g} and {MAX_VY_SE:g}: a position jump or a clock slip?)"
        )
    return Biases(b_r, se_r, b_vy, se_vy, sx, sy, float(np.sqrt(sigma2)), n)


def biases_line(fits: dict[str, dict]) -> str:
    """One line on the episodes report's `sensor_biases` (log -> fit or not_fitted): how many logs, the ranges taken off."""
    done = [f for f in fits.values() if "not_fitted" not in f]
    if not done:
        return f"sensor biases: none of {len(fits)} logs fitted (episodes report.json sensor_biases says why); values as logged"
    r = [float(f["yaw_rate_rad_s"]) for f in done]
    v = [float(f["vy_m_s"]) for f in done]
    kept = len(fits) - len(done)
    return (
        f"sensor biases taken off {len(done)} of {len(fits)} logs: yaw rate {min(r):+.4f} .. {max(r):+.4f} rad/s, "
        f"vy {min(v):+.4f} .. {max(v):+.4f} m/s" + (f"; {kept} kept as logged (report.json says why)" if kept else "")
    )
