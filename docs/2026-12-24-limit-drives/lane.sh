#!/bin/bash
# lane: train seed S of DDK on folder F's episodes, then evaluate (ddk, physics) and track (ddk, ltv)
F=$1; S=$2; TAG=$3
cd $F
OUT=/tmp/lseeds/${TAG}_s$S
mkdir -p $OUT/models
OMP_NUM_THREADS=1 .venv/bin/ddk train --variant ddk --episodes data/episodes --out $OUT/models/ddk --curve $OUT/curve.csv --params /tmp/lseeds/p_s$S.yaml > $OUT.train.log 2>&1 || exit 1
cp -a models/physics $OUT/models/
OMP_NUM_THREADS=1 .venv/bin/ddk evaluate --episodes data/episodes --models $OUT/models --out $OUT/eval --params /tmp/lseeds/params_eval.yaml > $OUT.eval.log 2>&1 || exit 1
.venv/bin/ddk track --plant suv --physics models/physics --profile data/synth/suv_production_profile.yaml --episodes data/episodes --model $OUT/models/ddk --out $OUT/track --params /tmp/lseeds/params_track.yaml > $OUT.track.log 2>&1 || exit 1
echo done $TAG $S
