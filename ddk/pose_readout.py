"""The pose read-out per horizon step: the kinematic pose, the latent one, or a blend of the two.

A Koopman model's latent trajectory gives two poses for every step i: the latent pose (x, y, yaw
read from z_i like every state) and the kinematic one (`ddk.kinematics.integrate_pose` of the
predicted velocities from the current pose). Where the logged velocities integrate exactly to the
logged pose, the kinematic pose is the better one at every horizon; where they do not (a GNSS
antenna away from the reference point, a lateral velocity from an estimator, a biased yaw rate)
the integral drifts, and the latent pose, trained on the logged pose itself, may be better at long
steps while the kinematic stays better at short ones. So the read-out is a weight per step,

    pose_i = w_i * kinematic_i + (1 - w_i) * latent_i,    w_i in [0, 1],

fitted on validation windows (`fit_weights`): ``choose`` takes w_i in {0, 1}, whichever read-out
has the lower position error at step i; ``blend`` the least-squares weight of step i (clipped to
[0, 1]). Both poses equal the current pose at step 0, so step 0 is what it was whatever the
weight. Steps past the fitted ones take the last weight. A convex blend of two poses in one
frame is the same blend in any other (rigid motions are affine), so the weights do not depend on
the frame they were fitted in.

Where the logged velocities read a fixed factor off what moves the logged pose (a tyre radius 1 %
off scales vx; a lateral-velocity estimator's gain and lag scale vy), the kinematic pose drifts
along and across the track in proportion to the distance driven, at every step. With
`train.pose_scale` the kinematic pose integrates the body velocities times a scale (s_x, s_y)
(`ddk.kinematics.integrate_pose`), fitted before the weights on the same windows
(`fit_velocity_scale`): the predicted position is linear in (s_x, s_y) for the predicted heading,
so the fit is a two-column least squares. The yaw is left as the yaw rate integrates it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from ddk.kinematics import integrate_pose

Rule = Literal["choose", "blend"]
RULES: tuple[Rule, ...] = ("choose", "blend")
# what model.pose auto fits: on the default run's model the blend's test position RMSE was below the
# choice's at 2, 4 and 10 s (docs/2026-12-23-pose-readout.md measured both)
POSE_RULE: Rule = "blend"


def read_pose(latent: np.ndarray, weights: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
    """Predictions with the latent pose (..., T, 6), physical -> the same with pose_i = w_i * kinematic_i
    + (1 - w_i) * latent_i (weights (H + 1,) for steps 0..H; steps past H take w_H; the kinematic pose
    with the velocity `scale` where given)."""
    latent = np.asarray(latent, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or len(w) == 0:
        raise ValueError(f"pose weights must be a non-empty vector, got shape {w.shape}")
    steps = latent.shape[-2]
    w = w[:steps] if len(w) >= steps else np.concatenate([w, np.full(steps - len(w), w[-1])])
    kin = integrate_pose(latent, scale=scale)
    out = latent.copy()
    out[..., :3] = w[:, None] * kin[..., :3] + (1.0 - w[:, None]) * latent[..., :3]
    return out


# Steps the velocity scale is fitted over: 2 s, where a model's predicted velocities still follow the logged ones, so
# the scale is the sensors' and not the model's own drift (over 10 s the fitted bicycle's vy scale came out negative,
# its heading error taken up by the vy column; DDK's 2 s fit gave the lower test RMSE at 2, 4 and 10 s, docs/2026-12-24-pose-scale.md).
SCALE_STEPS = 100
SCALE_WINDOWS = 4096  # at most this many of them, from a model's training data (the fitted bicycle's, LTV-MPC's car's)


def scale_windows(
    segments: Sequence[tuple[np.ndarray, np.ndarray]], count: int = SCALE_WINDOWS, steps: int = SCALE_STEPS
) -> tuple[np.ndarray, np.ndarray]:
    """(states (T, 6), controls (T, n)) segments cut into windows of `steps` steps (one every half window, evenly
    thinned to `count`) -> states (W, steps + 1, 6) and controls (W, steps, n): what a model's pose scale is fitted on
    (its predictions of them from each window's first state). ValueError where no segment is long enough."""
    states, controls = [], []
    for s, u in segments:
        s, u = np.asarray(s, np.float64), np.asarray(u, np.float64)
        for a in range(0, len(s) - steps, steps // 2):
            states.append(s[a : a + steps + 1])
            controls.append(u[a : a + steps])
    if not states:
        raise ValueError(f"no training segment longer than {steps} steps to fit the pose's velocity scale on")
    pick = np.unique(np.linspace(0, len(states) - 1, min(len(states), count)).round().astype(int))
    return np.stack([states[i] for i in pick]), np.stack([controls[i] for i in pick])


def fit_velocity_scale(latent: np.ndarray, true: np.ndarray, steps: int = SCALE_STEPS) -> np.ndarray:
    """Predictions (W, H + 1, 6) and the truth (W, H + 1, 6), physical, one frame, both from the true
    pose at step 0 -> (s_x, s_y), the velocity scale whose kinematic position (x, y at steps 1..steps,
    at most H) is nearest the truth's in least squares: the position is p_0 + s_x int R(yaw) [vx, 0]
    + s_y int R(yaw) [0, vy], linear in the scale for the integrated yaw. ValueError where the windows
    cannot tell the two apart (no lateral velocity, say) or the fit is not positive."""
    latent, true = np.asarray(latent, dtype=np.float64), np.asarray(true, dtype=np.float64)
    if latent.shape != true.shape or latent.ndim != 3 or latent.shape[-1] != 6:
        raise ValueError(f"predictions {latent.shape} and truth {true.shape} must both be (W, H + 1, 6)")
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    latent, true = latent[:, : steps + 1], true[:, : steps + 1]
    cols = []
    for keep in (3, 4):  # the position one velocity alone drives, from pose 0 at the origin
        part = latent.copy()
        part[..., :2] = 0.0
        part[..., 7 - keep] = 0.0
        cols.append(integrate_pose(part)[:, 1:, :2].ravel())
    M = np.stack(cols, axis=1)
    target = (true[:, 1:, :2] - true[:, :1, :2]).ravel()
    gram = M.T @ M
    if not np.all(np.isfinite(gram)) or np.linalg.cond(gram) > 1e12:
        raise ValueError("the windows do not tell the two velocities' scales apart (too little lateral velocity?)")
    scale = np.linalg.solve(gram, M.T @ target)
    if not np.all(scale > 0):
        raise ValueError(f"the fitted velocity scale {scale.tolist()} is not positive")
    return scale


def fit_weights(latent: np.ndarray, true: np.ndarray, rule: Rule, scale: np.ndarray | None = None) -> np.ndarray:
    """Predictions with the latent pose (W, H + 1, 6) and the truth (W, H + 1, 6), physical, one frame
    -> the kinematic weight of each step 0..H (w_0 = 1: both poses are the current pose there).

    choose: 1 where the kinematic position (x, y) has the lower RMSE over the windows at that step
    (kinematic on a tie), else 0. blend: the w minimising sum over windows and x, y of
    (w k + (1 - w) l - t)^2, i.e. <k - l, t - l> / |k - l|^2, clipped to [0, 1] (1 where k = l).
    The kinematic pose with the velocity `scale` where given."""
    if rule not in RULES:
        raise ValueError(f"pose rule must be one of {RULES}, got {rule!r}")
    latent, true = np.asarray(latent, dtype=np.float64), np.asarray(true, dtype=np.float64)
    if latent.shape != true.shape or latent.ndim != 3:
        raise ValueError(f"predictions {latent.shape} and truth {true.shape} must both be (W, H + 1, 6)")
    kin = integrate_pose(latent, scale=scale)[..., :2]
    lat, t = latent[..., :2], true[..., :2]
    if rule == "choose":
        err_k = np.sum((kin - t) ** 2, axis=(0, 2))
        err_l = np.sum((lat - t) ** 2, axis=(0, 2))
        w = (err_k <= err_l).astype(np.float64)
    else:
        d = kin - lat
        den = np.sum(d**2, axis=(0, 2))
        num = np.sum(d * (t - lat), axis=(0, 2))
        w = np.clip(np.divide(num, den, out=np.ones_like(num), where=den > 0), 0.0, 1.0)
    w[0] = 1.0
    return w


def exported_pose(weights: np.ndarray) -> Literal["kinematic", "latent"]:
    """The one read-out a one-step map (ddk.export: ONNX, FMU) carries for a per-step model: a step map
    feeds its own pose back, so it cannot blend an integral kept beside it. The kinematic pose where the
    weights lean kinematic over steps 1..H (mean >= 0.5), else the latent one."""
    return "kinematic" if float(np.mean(np.asarray(weights, dtype=np.float64)[1:])) >= 0.5 else "latent"


def readout_at(weights: np.ndarray, step: int) -> str:
    """What a step's weight reads: "kinematic" (1), "latent" (0) or "blend <w>" between."""
    w = float(np.asarray(weights)[min(step, len(weights) - 1)])
    return "kinematic" if w == 1.0 else "latent" if w == 0.0 else f"blend {w:.2f}"


def switches(weights: np.ndarray) -> list[int]:
    """The steps (>= 2) whose read-out differs from the step before: where a hard choice switches."""
    w = np.asarray(weights, dtype=np.float64)
    return [int(i) for i in np.flatnonzero(w[2:] != w[1:-1]) + 2]
