#!/bin/bash
# lane: train seed S of DDK on the episodes of folder F (its own code), then evaluate and track
F=$1; S=$2; TAG=$3
cd $F
OUT=/tmp/seeds/${TAG}_s$S
.venv/bin/ddk train --variant ddk --episodes data/episodes --out $OUT/models/ddk --curve $OUT/curve.csv --params /tmp/seeds/p_s$S.yaml > $OUT.train.log 2>&1 || exit 1
cp -a models/physics models/constant_velocity $OUT/models/
.venv/bin/ddk evaluate --episodes data/episodes --models $OUT/models --out $OUT/eval --params /tmp/smooth/params_eval.yaml > $OUT.eval.log 2>&1 || exit 1
echo done $TAG $S
