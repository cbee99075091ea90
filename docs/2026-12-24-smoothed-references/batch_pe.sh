#!/bin/bash
cd /tmp/pe
PY=/work/main/.venv/bin/python
for s in 0 1 2; do
  if [ $s = 0 ]; then M=models/ddk; else M=/tmp/seeds/def_s$s/models/ddk; fi
  echo "== paper seed $s"; MODEL=$M $PY /tmp/smooth/exp.py smooth 0.5 ddk,ltv 2>&1 | grep "vs used"
done
for q in "10.0, 3.0, 3.0" "10.0, 5.0, 5.0" "30.0, 3.0, 3.0" "10.0, 10.0, 1.0" "10.0, 1.0, 10.0" "10.0, 10.0, 10.0" "30.0, 10.0, 10.0" "30.0, 30.0, 30.0" "10.0, 30.0, 10.0" "10.0, 30.0, 30.0" "10.0, 100.0, 100.0"; do
  f=/tmp/smooth/pe_q.yaml
  sed "s/^    q: \[1000.0, 1000.0, 100.0, 10.0, 1.0, 1.0\]/    q: [1000.0, 1000.0, 100.0, $q]/" params.yaml > $f
  echo "== q $q"; PARAMS=$f $PY /tmp/smooth/exp.py smooth 0.5 ddk,ltv 2>&1 | grep "vs used"
  $PY -c "
import json; r=json.load(open('/tmp/smooth/res_smooth_0.5.json'))
for h in ('30|30','40|40'):
  d=r[f'ddk {h} used']['rates']; l=r[f'ltv {h} used']['rates']; print(h, 'steer rate x LTV', [round(a/b,2) for a,b in zip(d,l)], 'ddk', d)
"
done
