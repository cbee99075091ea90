"""A drive's position lever arm from its own rows (profile `position_lever_arm: auto`), by linear least squares.

x/y logged at a point a = (forward, left) away from the reference point, whose velocities and heading are
logged: p_log = p_ref + R(yaw) a. Over a short window [t0, t1] inside one segment,

    p_log(t1) - p_log(t0) - int_t0^t1 R(yaw) [vx, vy] dt = (R(yaw(t1)) - R(yaw(t0))) a + residual,

linear in a; the integral is the trapezoidal rule on the 20 ms grid (the convention of ddk.kinematics
integrate_pose, but with the logged heading: a biased gyro must not turn the integral). The windows'
equations are stacked and solved together.

What else makes the integral drift is fitted with it, since it is not the arm's: a scale error on vx (a
tyre radius) drifts along the track by the distance driven, which in a bend of radius r reads as
about scale * r of `left`; an offset on vy drifts sideways by offset * window, which reads as `forward`.
Both are columns of the same linear fit (`vx_scale`: the factor the logged vx is off by, less one;
`vy_offset` [m/s]), so the arm is what remains. (R(yaw1) - R(yaw0)) is a rotation times
2 sin(dyaw / 2): the arm's information is the same in every direction, and a drive without heading change
has none, whatever its length; nor does one circle at one speed tell `left` from the vx scale (scale * r is a
constant there). Such a drive is refused (`Unidentifiable`), never given a made-up arm.

The gridder does not use this (it streams, the fit needs the whole drive): ingest holds the drive's rows,
fits, moves x/y, then writes them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.channels import DT

WINDOW_S = 2.0  # [s] short: the drift of the velocities' errors over it stays small against the arm's swing
STEP_S = 0.5  # [s] a window starts every STEP_S
# the arm's information (the sum over windows of 4 sin^2(dyaw / 2), less what the drift columns take) a
# drive needs: its standard error is the residual / sqrt(information), so 4 halves the residual; a 2 s
# window through a 0.3 rad/s bend gives 0.35
MIN_INFORMATION = 4.0
# the largest standard error of an arm component a fit may have for ingest to apply it (`trusted`): beyond it the
# residual says positions and velocities disagree by more than an arm (a position jump, a clock slip), and the
# correction it would make to every x/y is not to be trusted
MAX_STANDARD_ERROR_M = 0.1


class Unidentifiable(ValueError):
    """The drive's heading changes too little (or it has too few windows) to tell the arm."""


@dataclass(frozen=True)
class LeverArmEstimate:
    forward: float  # [m]
    left: float  # [m]
    residual_m: float  # RMS of the fit's residuals, per coordinate and window
    windows: int
    information: float  # of the arm (see MIN_INFORMATION)
    standard_error_m: float  # of each arm component, from the residual
    vx_scale: float  # fitted with the arm (see the module docs)
    vy_offset: float  # [m/s]

    def to_dict(self) -> dict[str, float | int | list[float]]:
        return {
            "arm_m": [self.forward, self.left],
            "residual_m": self.residual_m,
            "windows": self.windows,
            "information": self.information,
            "standard_error_m": self.standard_error_m,
            "vx_scale": self.vx_scale,
            "vy_offset_m_s": self.vy_offset,
        }


def _windows(segment: np.ndarray, steps: int, every: int) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) row indices of the windows of `steps` steps lying inside one segment (consecutive rows)."""
    starts, ends = [], []
    edges = np.flatnonzero(np.diff(segment) != 0) + 1
    for lo, hi in zip(np.concatenate(([0], edges)), np.concatenate((edges, [len(segment)]))):
        s = np.arange(lo, hi - steps, every)
        starts.append(s)
        ends.append(s + steps)
    return np.concatenate(starts).astype(np.int64), np.concatenate(ends).astype(np.int64)


def _cumulative(f: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """The trapezoidal integral of f (rows, ...) from row 0; only differences within a segment are used."""
    inc = 0.5 * DT * (f[1:] + f[:-1])
    inc[segment[1:] != segment[:-1]] = 0.0
    return np.concatenate((np.zeros((1, *f.shape[1:])), np.cumsum(inc, axis=0)))


def estimate(
    segment: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    vx: np.ndarray,
    vy: np.ndarray,
    drift: bool = True,
    window_s: float = WINDOW_S,
    step_s: float = STEP_S,
) -> LeverArmEstimate:
    """The arm of one drive's grid rows (in time order; consecutive rows of a segment are DT apart).

    `drift`: fit the vx scale and vy offset with the arm (False: the arm alone, to measure what they bias)."""
    steps, every = round(window_s / DT), max(1, round(step_s / DT))
    i0, i1 = _windows(np.asarray(segment), steps, every)
    if len(i0) < 2:
        raise Unidentifiable(f"{len(i0)} windows of {window_s:g} s inside its segments: too short to fit a lever arm")
    c, s = np.cos(yaw), np.sin(yaw)
    integrals = _cumulative(np.stack([vx * c - vy * s, vx * s + vy * c, vx * c, vx * s, -s, c], axis=1), segment)
    d = integrals[i1] - integrals[i0]
    dc, ds = c[i1] - c[i0], s[i1] - s[i0]
    lhs = np.concatenate((x[i1] - x[i0] - d[:, 0], y[i1] - y[i0] - d[:, 1]))
    cols = [np.concatenate((dc, ds)), np.concatenate((-ds, dc))]
    if drift:
        cols += [np.concatenate((d[:, 2], d[:, 3])), np.concatenate((d[:, 4], d[:, 5]))]
    a = np.stack(cols, axis=1)
    gram = a.T @ a
    # the arm's information once the drift columns have taken theirs: the Schur complement's smaller eigenvalue
    # (pinv: a drive that never moves has no vx-scale column at all, and nothing to tell the arm by either)
    info_block = gram[:2, :2] - (gram[:2, 2:] @ np.linalg.pinv(gram[2:, 2:]) @ gram[2:, :2] if drift else 0.0)
    information = float(np.linalg.eigvalsh(info_block)[0])
    if not information >= MIN_INFORMATION:
        turn = float(np.max(np.abs(np.angle(np.exp(1j * (yaw[i1] - yaw[i0]))))))
        raise Unidentifiable(
            f"too little heading change (in bends of too few radii) to fit a lever arm: information {information:.3g} < {MIN_INFORMATION:g} "
            f"over {len(i0)} windows of {window_s:g} s (largest turn in one: {turn:.3g} rad)"
        )
    theta, *_ = np.linalg.lstsq(a, lhs, rcond=None)
    res = lhs - a @ theta
    rms = float(np.sqrt(np.mean(res**2)))
    return LeverArmEstimate(
        forward=float(theta[0]),
        left=float(theta[1]),
        residual_m=rms,
        windows=len(i0),
        information=information,
        standard_error_m=rms / float(np.sqrt(information)),
        # p_log's drift = (scale) * int R [vx, 0]: the logged vx is 1 + scale times the true one, so the fit's
        # coefficient is -scale / (1 + scale)
        vx_scale=float(-theta[2] / (1.0 + theta[2])) if drift else 0.0,
        vy_offset=float(-theta[3]) if drift else 0.0,
    )


def to_reference_point(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, arm: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """x/y at the arm -> the reference point's: less the arm turned by yaw (as the Gridder does for a declared arm)."""
    fwd, left = arm
    c, s = np.cos(yaw), np.sin(yaw)
    return x - (c * fwd - s * left), y - (s * fwd + c * left)


def trusted(estimate: LeverArmEstimate, window_s: float = WINDOW_S, step_s: float = STEP_S) -> LeverArmEstimate:
    """`estimate` if it is good enough to move a drive's positions by, else Unidentifiable naming the poor fit.

    The windows overlap (window_s / step_s of them share each stretch of the drive), so their residuals are
    correlated and `standard_error_m` (independent windows) is that factor's square root too small: the check
    takes it in."""
    se = estimate.standard_error_m * float(np.sqrt(max(window_s / step_s, 1.0)))
    if not se <= MAX_STANDARD_ERROR_M:
        raise Unidentifiable(
            f"the fit is too poor to trust: standard error {se:.3g} m > {MAX_STANDARD_ERROR_M:g} m (residual "
            f"{estimate.residual_m:.3g} m over {estimate.windows} windows: positions and velocities disagree by more than an arm)"
        )
    return estimate
