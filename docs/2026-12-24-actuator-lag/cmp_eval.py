"""Open-loop RMSE of one model in one metrics.json over another's: cmp_eval.py A.json B.json MODEL_A MODEL_B."""

import json
import sys

a = json.load(open(sys.argv[1]))
b = json.load(open(sys.argv[2]))
ma, mb = sys.argv[3], sys.argv[4]
for h in ("2s", "4s", "10s"):
    print(
        h,
        " ".join(
            f"{c} {a[ma][h][c]['rmse']:.4g}/{b[mb][h][c]['rmse']:.4g}={a[ma][h][c]['rmse'] / b[mb][h][c]['rmse']:.2f}"
            for c in ("x", "y", "yaw", "vx", "vy", "yaw_rate")
        ),
    )
