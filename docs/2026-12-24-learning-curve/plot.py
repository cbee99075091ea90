"""The learning curve's figure: test RMSE against minutes of training data, DDK against the fitted bicycle.

python docs/2026-12-24-learning-curve/plot.py docs/2026-12-24-learning-curve/curve.json docs/2026-12-24-learning-curve/curve.png
"""

from __future__ import annotations

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

STATES = ["x", "y", "yaw", "vx", "vy", "yaw_rate"]
UNITS = {"x": "m", "y": "m", "yaw": "rad", "vx": "m/s", "vy": "m/s", "yaw_rate": "rad/s"}
NAMES = {"physics": "fitted bicycle", "ddk_start_off": "DDK"}


def main(src: str, out: str) -> None:
    curve = json.load(open(src))
    horizons = list(curve["rows"][0]["cells"])
    fig, axes = plt.subplots(len(horizons), len(STATES), figsize=(3.0 * len(STATES), 2.6 * len(horizons)), squeeze=False)
    for model, style in (("physics", "s--"), ("ddk_start_off", "o-")):
        rows = [r for r in curve["rows"] if r["model"] == model]
        minutes = [r["minutes"] for r in rows]
        for i, h in enumerate(horizons):
            for j, s in enumerate(STATES):
                ax = axes[i, j]
                ax.plot(minutes, [r["cells"][h][s]["rmse"] for r in rows], style, label=NAMES.get(model, model))
                ax.set_xscale("log")
                ax.set_xticks(minutes, [f"{m:.0f}" for m in minutes])
                ax.minorticks_off()
                ax.set_title(f"{s} at {h} [{UNITS[s]}]", fontsize=9)
                if i == len(horizons) - 1:
                    ax.set_xlabel("training data [min]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"test RMSE ({curve['windows']} windows of the default run's test split) against minutes of training data")
    fig.tight_layout()
    fig.savefig(out, dpi=90)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
