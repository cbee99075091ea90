#!/bin/bash
# sensors on, arm declared, pose_scale on for DDK and the bicycle: refit, retrain DDK, evaluate every model, track
set -e
cd /tmp/son5
export DVC_NO_ANALYTICS=1 PATH=/tmp/son5/.venv/bin:$PATH
date
mkdir -p models_s && for m in edmdc constant_velocity ddk_paper wddk deepedmd lran; do rm -rf models_s/$m; cp -r models/$m models_s/$m; done
ddk baseline physics --episodes data/episodes --out models_s/physics --profile data/synth/suv_production_profile.yaml --params params.yaml > /tmp/s_phys.log 2>&1
OMP_NUM_THREADS=1 ddk train --variant ddk --episodes data/episodes --out models_s/ddk --curve /tmp/s_curve.csv --params params.yaml > /tmp/s_train.log 2>&1
date
ddk evaluate --episodes data/episodes --models models_s --out /tmp/s_eval --params params.yaml > /tmp/s_eval.log 2>&1
date
ddk track --plant suv --physics models_s/physics --profile data/synth/suv_production_profile.yaml --episodes data/episodes --model models_s/ddk --out /tmp/s_track --params params.yaml > /tmp/s_track.log 2>&1
date
echo done
