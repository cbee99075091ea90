#!/bin/bash
# fresh clone of h/arm, the four sensor keys on (A_REAL_CAR) in params.yaml, the arm declared -> make repro
rm -rf /tmp/son5 && git clone -q -b h/arm /tmp/wt_arm /tmp/son5 && cd /tmp/son5 && git log --oneline -1
sed -i 's/^  ins_lever_arm: \[0.0, 0.0\]/  ins_lever_arm: [-1.4, 0.3]/; s/^  vy_estimator: false /  vy_estimator: true  /; s/^  vx_scale_error: 0.0 /  vx_scale_error: 0.01/; s/^  yaw_rate_bias: 0.0 /  yaw_rate_bias: 0.003/' params.yaml
sed -n 13,30p params.yaml
export DVC_NO_ANALYTICS=1
/usr/bin/time -v make repro
echo "rc=$?"
.venv/bin/dvc status
