# Every stage calls the `ddk` CLI; its paths live here (and in params.yaml where a user chooses them).
stages:
  synth:
    cmd: ddk synth --params params.yaml --out data/synth
    deps:
      - pipeline/synth
    params:
      - synth
    outs:
      - data/synth

  ingest:
    cmd: >-
      ddk ingest --logs ${ingest.logs} --dbc ${ingest.dbc} --profile ${ingest.profile}
      --out data/ingested --params params.yaml
    deps:
      - ${ingest.logs}
      - ${ingest.dbc}
      - ${ingest.profile}
      - pipeline/ingest.py
      - pipeline/decode.py
      - pipeline/resample.py
      - pipeline/profile.py
      - pipeline/transforms.py
      - pipeline/readers
    params:
      - ingest
    outs:
      - data/ingested

  episodes:
    cmd: ddk episodes --ingested data/ingested --out data/episodes --params params.yaml
    deps:
      - data/ingested
      - pipeline/episodes.py
    params:
      - episodes
    outs:
      - data/episodes

  train:
    foreach: ${models.koopman}
    do:
      cmd: >-
        ddk train --variant ${item} --episodes data/episodes --out models/${item}
        --curve results/train/${item}.csv --params params.yaml
      deps:
        - data/episodes
        - ddk/model.py
        - ddk/koopman.py
        - ddk/losses.py
        - ddk/train.py
        - ddk/windows.py
        - pipeline/train.py
      params:
        - model
        - train
      outs:
        - models/${item}
      plots:
        - results/train/${item}.csv:
            x: epoch
            y: val_loss
            cache: false

  baseline:
    foreach: ${models.baselines}
    do:
      cmd: ddk baseline ${item} --episodes data/episodes --out models/${item} --params params.yaml
      deps:
        - data/episodes
        - ddk/baselines
        - pipeline/baselines.py
      params:
        - baselines.${item}
      outs:
        - models/${item}

  evaluate:
    cmd: >-
      ddk evaluate --episodes data/episodes
      --model models/ddk --model models/ddk_paper --model models/wddk --model models/deepedmd --model models/lran
      --model models/edmdc --model models/physics --model models/constant_velocity
      --out results/evaluate --params params.yaml
    deps:
      - data/episodes
      - models/ddk
      - models/ddk_paper
      - models/wddk
      - models/deepedmd
      - models/lran
      - models/edmdc
      - models/physics
      - models/constant_velocity
      - pipeline/evaluate.py
      - pipeline/plots.py
    params:
      - evaluate
    outs:
      - results/evaluate/plots
      - results/evaluate/windows.csv
      - results/evaluate/summary.json
      - results/evaluate/eigenvalues.json
    metrics:
      - results/evaluate/metrics.json:
          cache: false
    plots:
      - results/evaluate/horizon_rmse.csv:
          x: horizon_s
          y: rmse
          cache: false
      - results/evaluate/curves:
          x: step
          cache: false

  replay:
    cmd: >-
      ddk replay ${ingest.logs} --dbc ${ingest.dbc} --profile ${ingest.profile} --model models/ddk
      --episodes data/episodes --split test --no-live --out results/replay/summary.json --params params.yaml
    deps:
      - ${ingest.logs}
      - data/episodes
      - models/ddk
      - pipeline/replay
      - pipeline/stream.py
      - pipeline/evaluate.py
      - pipeline/decode.py
      - pipeline/ingest.py
      - pipeline/resample.py
      - pipeline/readers
    params:
      - replay
    metrics:
      - results/replay/summary.json:
          cache: false

  track:
    cmd: ddk track --episodes data/episodes --model models/ddk --out results/track --params params.yaml
    deps:
      - data/episodes
      - models/ddk
      - pipeline/track
      - pipeline/plots.py
      - ddk/readout.py
      - ddk/mpc.py
      - ddk/ltv_mpc.py
      - ddk/pure_pursuit.py
    params:
      - track
    outs:
      - results/track/plots
      - results/track/report.md
    metrics:
      - results/track/metrics.json:
          cache: false

  report:
    cmd: >-
      ddk report --evaluate results/evaluate --ingest-report data/ingested/report.json --models models
      --replay results/replay/summary.json --track results/track/metrics.json
      --params params.yaml --out results/report
    deps:
      - results/evaluate/metrics.json
      - results/evaluate/summary.json
      - results/evaluate/eigenvalues.json
      - results/evaluate/horizon_rmse.csv
      - results/evaluate/plots
      - results/replay/summary.json
      - results/track/metrics.json
      - results/track/plots
      - data/ingested/report.json
      - models/ddk
      - models/ddk_paper
      - models/wddk
      - models/deepedmd
      - models/lran
      - models/edmdc
      - models/physics
      - models/constant_velocity
      - pipeline/report
    outs:
      - results/report
