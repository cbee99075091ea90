"""Tracking references: windows of the test split and a hand-made two-bend course driven on the plant."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from pipeline.channels import DT, STATE
from pipeline.errors import ConfigError
from pipeline.synth.vehicle import SuvPlant, VehicleParams
from pipeline.track.noise import smooth


@dataclass(frozen=True)
class Reference:
    name: str
    states: np.ndarray  # (T, 6) physical, one 20 ms step apart, in one fixed frame
    # What follows the scored window (the same drive continued), shown to the controllers' horizon
    # near the end but never scored. Without it the horizon past the end held the last point: a
    # position that stops while its speed does not, which made every MPC brake over the last
    # N_p steps and set the max errors of the test references (up to 0.7 m P2P, 2-4 m/s vx).
    preview: np.ndarray = field(default_factory=lambda: np.empty((0, 6)))
    # The controls logged (or scripted) between the states, (T - 1, 2) steering wheel [rad], pedal: what the
    # controls plot draws each controller's against; (0, 2) where the reference has none.
    controls: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    # The states as logged where `states` (and `preview`) are their smoothing (`smoothed`); None where they are
    # the log's (or the plant's) own. The noise floor is estimated on these: what the smoothing took away.
    logged: np.ndarray | None = None

    def smoothed(self, window_s: float, dt: float = DT) -> Reference:
        """This reference with its states and preview through `pipeline.track.noise.smooth` over `window_s`, as one
        drive (the scored end's fit sees the drive continue); `window_s` 0: itself. The controls stay as logged."""
        if window_s <= 0:
            return self
        both = np.vstack([self.states, self.preview])
        try:
            fit = smooth(both, dt, window_s)
        except ValueError as exc:
            raise ConfigError(f"track.reference_smoothing_s {window_s}: reference {self.name}: {exc}") from None
        n = len(self.states)
        return Reference(self.name, fit[:n], fit[n:], self.controls, self.states if self.logged is None else self.logged)


def references_from_episodes(
    test: pd.DataFrame, count: int, length_s: float, seed: int, preview_steps: int = 0, controls: tuple[str, ...] = ()
) -> list[Reference]:
    """`count` windows of `length_s` from distinct, long enough test episodes (seeded choice), each with
    up to `preview_steps` following rows of its episode as the unscored preview, and the logged `controls`
    columns (when named) between its states."""
    steps = int(round(length_s / DT)) + 1
    missing = [c for c in ("episode", *STATE, *controls) if c not in test.columns]
    if missing:
        raise ConfigError(f"test split lacks column(s) {missing}")
    groups = [(e, g) for e, g in test.groupby("episode", sort=True) if len(g) >= steps]
    if count and not groups:
        raise ConfigError(f"no test episode is {length_s} s long; lower track.reference_s")
    rng = np.random.default_rng(seed)
    chosen: np.ndarray | list[int] = rng.choice(len(groups), size=min(count, len(groups)), replace=False) if count else []
    out = []
    for i in sorted(int(c) for c in chosen):
        e, g = groups[i]
        # leave room for the preview where the episode allows it
        start = int(rng.integers(0, max(len(g) - steps - preview_steps, 0) + 1))
        rows = g[list(STATE)].to_numpy(np.float64)
        logged = g[list(controls)].to_numpy(np.float64)[start : start + steps - 1] if controls else np.empty((0, 2))
        name = f"test_ep{int(e)}_{start}"
        out.append(Reference(name, rows[start : start + steps], rows[start + steps : start + steps + preview_steps], logged))
    return out


def hand_made_course(params: VehicleParams | None = None, dt_sim: float = 0.002, preview_steps: int = 0) -> Reference:
    """Straight at 20 m/s, a hard stop-and-turn into a tight left bend, a short straight, then a
    tight right bend entered under full braking (the paper's demanding "second bend").
    Driven open loop on the plant, so the reference is exactly what this vehicle can do."""
    plant = SuvPlant(params, dt=dt_sim)
    # (duration [s], steering wheel [rad] at the end of the segment, pedal): ramps between segments
    script = [
        (3.0, 0.0, 0.15),
        (1.5, 0.0, -0.7),
        (2.5, 4.0, 0.1),
        (1.0, 0.0, 0.4),
        (2.0, 0.0, 0.3),
        (1.2, -1.0, -0.9),
        (2.5, -5.0, 0.05),
        (1.0, 0.0, 0.3),
        (2.0, 0.0, 0.2),
    ]
    steer = 0.0
    # settled at the first controls, as the closed loop starts the car (run_closed_loop)
    s = plant.reset(0.0, 0.0, 0.0, 20.0, steer_wheel=steer, pedal=script[0][2])
    states, controls = [s], []
    for dur, steer_end, pedal in script:
        n = int(round(dur / DT))
        for k in range(n):
            sw = steer + (steer_end - steer) * min(1.0, (k + 1) / max(1, n // 2))
            states.append(plant.step(sw, pedal, DT))
            controls.append((sw, pedal))
        steer = steer_end
    tail = []  # the preview: the last segment driven on
    for _ in range(preview_steps):
        tail.append(plant.step(steer, script[-1][2], DT))
    return Reference("hand_made_two_bends", np.array(states), np.array(tail).reshape(-1, 6), np.array(controls))
