#!/bin/bash
# lane: train DDK seed S on the worked example's episodes EP (TAG), evaluate it beside the car's bicycle
EP=$1; S=$2; TAG=$3
cd /tmp/car
OUT=/tmp/cs/${TAG}_s$S
.venv/bin/ddk train --variant ddk --episodes $EP --out $OUT/models/ddk --curve $OUT/curve.csv --params /tmp/cs/p_s$S.yaml > $OUT.train.log 2>&1 || exit 1
cp -a models/physics models/constant_velocity $OUT/models/
.venv/bin/ddk evaluate --episodes $EP --models $OUT/models --out $OUT/eval --params /tmp/cs/p_eval.yaml > $OUT.eval.log 2>&1 || exit 1
echo done $TAG $S
