#!/bin/bash
# LTV-MPC at N = 40 on the sensors-on folder (/tmp/son5), the closed loop's view with one sensor effect off at a time
# (the data, models and references stay the sensors-on ones; only what the controller sees in the loop changes)
cd /tmp/son5
for v in all novy novx nobias; do
  python - "$v" <<'PY'
import sys, yaml
v = sys.argv[1]
e = yaml.safe_load(open("params.yaml"))
e["track"].update(controllers=["ltv"], horizons=[40], workers=1, compare_outputs=False)
if v == "novy": e["synth"]["vy_estimator"] = False
if v == "novx": e["synth"]["vx_scale_error"] = 0.0
if v == "nobias": e["synth"]["yaw_rate_bias"] = 0.0
yaml.safe_dump(e, open(f"/tmp/ltv_{v}.yaml", "w"), sort_keys=False)
PY
  OMP_NUM_THREADS=1 ddk track --plant suv --physics models_s/physics --profile data/synth/suv_production_profile.yaml --episodes data/episodes --model models/ddk --out /tmp/ltv_$v --params /tmp/ltv_$v.yaml > /tmp/ltv_$v.log 2>&1
  echo "$v rc=$?"
done
