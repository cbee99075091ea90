"""Closed-loop simulation of many episodes at once: routes, driver and plant."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.channels import DT
from pipeline.synth.driver import Driver, Route, excitation_schedule, make_route
from pipeline.synth.vehicle import N_OUT, N_STATE, VehicleParams, record_now, simulate_interval

REC_DT = 0.01  # [s] output recording step: every sensor period is a multiple of it
# Every third drive (1, 4, 7, ...) is an excitation drive, as a test campaign mixes test-track sessions
# into normal driving. The others are byte-identical to a run without excitation (its own seeded
# stream), and with the default split (episodes.seed 11) the test logs suv_002, suv_006, suv_017 are
# none of them: the tracking references and the test cells stay normal driving.
EXCITE_EVERY, EXCITE_FIRST = 3, 1
# Every fourth drive (3, 7, 11, ...) is a drive near the limits (synth.limit_drives > 0), as a vehicle-dynamics
# campaign logs a few: bends taken and braking done up to the tyres' limit. With the default split these are
# training drives (none of suv_002, suv_006, suv_017 under test, nor suv_012, suv_016, suv_018 in validation),
# and every other drive is byte-identical to a run without them (their own seeded stream).
LIMIT_EVERY, LIMIT_FIRST = 4, 3
LIMIT_LATERAL = (0.8, 1.0)  # bends at up to this share of synth.limit_drives (per drive, uniform)
LIMIT_BRAKE = (0.7, 1.0)  # braking ahead of them at this share


def limited(episode: int) -> bool:
    """Whether drive `episode` is driven near the limits (when synth.limit_drives > 0)."""
    return episode % LIMIT_EVERY == LIMIT_FIRST


def excited(episode: int) -> bool:
    """Whether drive `episode` carries steering excitation (when synth.excitation > 0)."""
    return episode % EXCITE_EVERY == EXCITE_FIRST


@dataclass(frozen=True)
class Simulation:
    """Everything the sensor models need, per episode."""

    rec: np.ndarray  # (N, K_rec, N_OUT) outputs at tau = k * REC_DT, k = 0 .. 2*steps
    cmd: np.ndarray  # (N, steps + 1, 2) command knots at tau = k * DT (linear in between)
    routes: list[Route]


def simulate(
    n_episodes: int,
    duration_s: float,
    seed: int,
    dt_sim: float = 0.002,
    params: VehicleParams | None = None,
    progress: Callable[[float], None] | None = None,
    excitation: float = 0.0,
    limit: float = 0.0,
) -> Simulation:
    """Drive `n_episodes` seeded routes for `duration_s` each; all episodes step together. `excitation` [m/s^2]
    sizes the steering excitation of the `excited` drives (0 = none); `limit` [m/s^2] the cornering and braking
    of the `limited` drives (0 = none)."""
    p = params or VehicleParams()
    n_sub = int(round(DT / dt_sim))
    if n_sub < 2 or abs(n_sub * dt_sim - DT) > 1e-12 or n_sub % 2:
        raise ValueError(f"dt_sim must divide {DT} s into an even number of steps, not {dt_sim}")
    steps = int(round(duration_s / DT))
    routes = []
    starts = np.zeros((n_episodes, N_STATE))
    brake = np.zeros(n_episodes)
    for e in range(n_episodes):
        rng = np.random.default_rng([seed, e, 0])
        x0, y0 = rng.uniform(-2000.0, 2000.0, 2)
        # Heading in (-pi, pi/2]: both ways of turning a compass heading into yaw start the same.
        h0 = rng.uniform(-np.pi + 0.1, np.pi / 2 - 0.1)
        style = {}
        if limit > 0.0 and limited(e):
            lat, ahead = np.random.default_rng([seed, e, 5]).uniform(*np.transpose([LIMIT_LATERAL, LIMIT_BRAKE]))
            style = {"lateral_accel": limit * float(lat), "brake_accel": limit * float(ahead)}
            brake[e] = limit
        routes.append(make_route(rng, 28.0 * duration_s + 200.0, x0, y0, h0, **style))
        starts[e, :3] = (x0, y0, h0)
    schedule = np.zeros((n_episodes, steps))
    for e in range(n_episodes):
        if excitation > 0.0 and excited(e):
            schedule[e] = excitation_schedule(np.random.default_rng([seed, e, 4]), steps)  # 3: sensor_errors
    driver = Driver(routes, p, np.random.default_rng([seed, 10**6]), excitation=schedule, excitation_accel=excitation, brake_accel=brake)
    pa = p.as_array()
    rec = np.empty((n_episodes, 2 * steps + 1, N_OUT))
    cmd = np.zeros((n_episodes, steps + 1, 2))
    states = starts
    record_now(states, cmd[:, 0], pa, rec, 0)
    every = max(steps // 100, 1)
    for k in range(steps):
        # The driver reacts to the state at k*DT; its command is reached one step later.
        cmd[:, k + 1] = driver.update(states)
        simulate_interval(states, cmd[:, k], cmd[:, k + 1], dt_sim, n_sub, n_sub // 2, pa, rec, 2 * k + 1)
        if progress is not None and (k + 1) % every == 0:
            progress((k + 1) / steps)
    return Simulation(rec, cmd, routes)
