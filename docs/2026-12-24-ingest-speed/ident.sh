#!/bin/bash
# ingest the default run's 20 production drives and a clean recording with main and the worktree; compare
set -e
S=/tmp/fresh4/data/synth
[ -d /tmp/ib/clean20 ] || (cd /tmp && PYTHONPATH=/work/main /work/main/.venv/bin/python -c "
from pathlib import Path
from pipeline.synth.stage import SynthConfig, run_synth
run_synth(SynthConfig(seed=5, episodes=3, duration_s=200.0, recording='clean', workers=1), Path('/tmp/ib/clean20'))")
for r in main wt; do
  root=/work/main; [ $r = wt ] && root=/work/wt/ingest
  rm -rf /tmp/ib/out_$r /tmp/ib/o; mkdir -p /tmp/ib/o
  (cd /tmp && PYTHONPATH=$root /work/main/.venv/bin/python -m pipeline ingest --logs $S/logs --dbc $S/suv_production.dbc --profile $S/suv_production_profile.yaml --out /tmp/ib/o/prod --params /tmp/fresh4/params.yaml >/dev/null 2>&1)
  (cd /tmp && PYTHONPATH=$root /work/main/.venv/bin/python -m pipeline ingest --logs /tmp/ib/clean20/logs --dbc /tmp/ib/clean20/suv.dbc --profile /tmp/ib/clean20/suv_profile.yaml --out /tmp/ib/o/clean --params /tmp/fresh4/params.yaml >/dev/null 2>&1)
  mv /tmp/ib/o /tmp/ib/out_$r
done
/work/main/.venv/bin/python - <<'PY'
import pyarrow.parquet as pq, pathlib, filecmp, json
a, b = pathlib.Path('/tmp/ib/out_main'), pathlib.Path('/tmp/ib/out_wt')
n = bad = 0
for p in sorted(a.rglob('*')):
    if p.is_dir(): continue
    q = b / p.relative_to(a)
    n += 1
    if p.suffix == '.parquet':
        ta, tb = pq.read_table(p), pq.read_table(q)
        ok = ta.equals(tb, check_metadata=True) and filecmp.cmp(p, q, shallow=False) or ta.equals(tb, check_metadata=True)
        same_bytes = filecmp.cmp(p, q, shallow=False)
        if not ok: bad += 1; print('TABLE DIFFERS', p)
    elif p.name == 'manifest.json':
        continue  # hashes of the files
    else:
        if not filecmp.cmp(p, q, shallow=False): bad += 1; print('DIFFERS', p)
print(f'{n} files compared, {bad} differ (tables: values+schema metadata; others: bytes; manifest.json skipped)')
PY
