"""Each tracking reference against the training envelope: does it ask the controllers for what the model never saw?

A learned model is asked, in closed loop, to drive the reference's manoeuvre; where the reference leaves what its
training data covered (the hand-made course brakes at pedal -0.9 into its second bend, the synthetic SUV's drivers
never below -0.39), a tracking error there measures extrapolation, not tracking. The box is the evaluation
envelope's (`pipeline.episodes.envelope.Box`: the training split's [0.1th, 99.9th] percentile per quantity, over
speed, yaw rate, centripetal acceleration vx * yaw rate, steering and the longitudinal command); a reference's
rows are its steps with the controls logged between them (the states at steps 0 .. T-2 with the controls
applied there), and it lies outside the envelope, as a window does, when more than `MAX_OUTSIDE_SHARE` of its
rows leave the box.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.episodes.envelope import MAX_OUTSIDE_SHARE, Box, quantities_of, quantity_names
from pipeline.track.references import Reference


def _quantities(states: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """(T, 6) states and (T', 2) controls -> (min(T, T'), 5) rows in `quantity_names` order (`quantities_of`)."""
    n = min(len(states), len(controls))
    return quantities_of(states[:n, 3], states[:n, 5], controls[:n, 0], controls[:n, 1])


def training_box(segments: Sequence[tuple[np.ndarray, np.ndarray]], longitudinal: str) -> Box:
    """The envelope of the training split's (states, controls) segments (physical, `load_training_segments`)."""
    values = np.vstack([_quantities(s, u) for s, u in segments])
    if not len(values):
        raise ValueError("no training rows to take the envelope of")
    return Box.of_training(quantity_names(longitudinal), values)


def reference_envelope(box: Box, references: Sequence[Reference]) -> dict:
    """metrics.json's `envelope`: the box ({quantity: [lo, hi]}) and per reference with logged controls its share of
    rows outside it, that share per quantity, its range per quantity and whether it lies outside (a reference
    without controls has no rows to place and is left out)."""
    per: dict[str, dict] = {}
    for ref in references:
        if not len(ref.controls):
            continue
        values = _quantities(ref.states, ref.controls)
        out = box.outside(values)
        share = float(out.any(axis=1).mean())
        per[ref.name] = {
            "share_outside": share,
            "outside": bool(share > MAX_OUTSIDE_SHARE),
            "share_by_quantity": {q: float(out[:, i].mean()) for i, q in enumerate(box.names)},
            "range": {q: [float(values[:, i].min()), float(values[:, i].max())] for i, q in enumerate(box.names)},
        }
    return {
        "box": {q: [float(box.lo[i]), float(box.hi[i])] for i, q in enumerate(box.names)},
        "max_outside_share": MAX_OUTSIDE_SHARE,
        "references": per,
    }
