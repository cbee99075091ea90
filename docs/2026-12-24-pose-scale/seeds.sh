#!/bin/bash
# seeds 1 and 2 of DDK with train.pose_scale on the sensors-on data, each scored with the scaled bicycle
cd /tmp/son5
export PATH=/tmp/son5/.venv/bin:$PATH
k=$1
mkdir -p models_seed$k && rm -rf models_seed$k/physics && cp -r models_s/physics models_seed$k/physics
OMP_NUM_THREADS=1 ddk train --variant ddk --episodes data/episodes --out models_seed$k/ddk --curve /tmp/s_seed$k.csv --params /tmp/s_seed$k.yaml > /tmp/s_seed${k}_train.log 2>&1
OMP_NUM_THREADS=1 ddk evaluate --episodes data/episodes --models models_seed$k --out /tmp/s_seed${k}_eval --params /tmp/s_seed${k}_eval.yaml > /tmp/s_seed${k}_evaluate.log 2>&1
echo "seed $k rc=$?"
