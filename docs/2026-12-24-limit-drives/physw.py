"""params for the track stage with the MPC weights moved to the physical weights of the default data's normalisation.

The weights are in normalised units (q / scale^2 in physical ones), so data with other scales move them; this writes
OUT with q and r scaled by (scale_new / scale_old)^2 per channel, and only DDK-MPC and LTV-MPC.
    python physw.py OLD_NORMALISATION NEW_NORMALISATION PARAMS OUT
"""

import json
import sys

import yaml

old, new = (json.load(open(p)) for p in sys.argv[1:3])
p = yaml.safe_load(open(sys.argv[3]))
states = ("x", "y", "yaw", "vx", "vy", "yaw_rate")
ratio = [(new["state"][k]["scale"] / old["state"][k]["scale"]) ** 2 for k in states]
p["track"]["mpc"]["q"] = [q * f for q, f in zip(p["track"]["mpc"]["q"], ratio, strict=True)]
ratio_u = [(new["control"][k]["scale"] / old["control"][k]["scale"]) ** 2 for k in ("steer", "pedal")]
p["track"]["mpc"]["r"] = [r * f for r, f in zip(p["track"]["mpc"]["r"], ratio_u, strict=True)]
p["track"]["controllers"] = ["ddk", "ltv"]
p["track"]["compare_outputs"] = False
print(p["track"]["mpc"]["q"], p["track"]["mpc"]["r"])
yaml.safe_dump(p, open(sys.argv[4], "w"), sort_keys=False)
