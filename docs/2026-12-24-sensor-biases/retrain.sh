#!/bin/bash
# retrain.sh FOLDER TAG 'overrides': DDK retrained on a finished run's episodes (FOLDER/data/episodes, one thread) with
# params.yaml plus the overrides (a Python dict of 'section.key': value), scored beside FOLDER's fitted bicycle; the
# model, its params and its evaluate folder go to /tmp/retrain/TAG. Two of them side by side fill the two cores.
#   bash retrain.sh /tmp/run rad85s1 "{'model.init_radius': [0.85, 0.9999], 'train.seeds': [1]}"
set -e
here=$(cd "$(dirname "$0")" && pwd)
cd "$1"
export PATH=$1/.venv/bin:$PATH OMP_NUM_THREADS=1
d=/tmp/retrain/$2
rm -rf "$d" && mkdir -p "$d" && cp -r models/physics "$d/physics"
python3 - "$3" "$d" <<'PY'
import ast, sys, yaml
P = yaml.safe_load(open("params.yaml"))
for k, v in ast.literal_eval(sys.argv[1]).items():
    sec, key = k.split(".")
    P[sec][key] = v
yaml.safe_dump(P, open(f"{sys.argv[2]}/params.yaml", "w"), sort_keys=False)
P["models"] = {"koopman": ["ddk"], "baselines": ["physics"]}  # evaluate scores these two only
yaml.safe_dump(P, open(f"{sys.argv[2]}/params_eval.yaml", "w"), sort_keys=False)
PY
ddk train --variant ddk --episodes data/episodes --out "$d/ddk" --curve "$d/curve.csv" --params "$d/params.yaml" > "$d/train.log" 2>&1
ddk evaluate --episodes data/episodes --models "$d" --out "$d/eval" --params "$d/params_eval.yaml" > "$d/evaluate.log" 2>&1
python3 "$here/verdict.py" "$d/eval"
