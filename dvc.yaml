# Every stage calls the `ddk` CLI; its paths live here (and in params.yaml where a user chooses them).
# The pipeline follows the data: a stage under `foreach: ${pipeline.X}` runs once per entry of params.yaml's
# pipeline.X and not at all for [] (`ddk init` writes that section for a dataset; synth, ingest and track
# check it against the data, pipeline/plan.py). replay and track write inside results/evaluate/, so that the
# report's one dependency on that folder covers whichever of them ran.
# deps: the packages (and top-level modules) a stage runs: its CLI module, pipeline/cli/_common.py, the library
# packages, the model loaders; held by tests/test_dvc_stage_deps.py; left out: other commands' CLI modules, the
# command table, progress display, error classes, package docstrings (none changes what a stage writes).
stages:
  synth:
    foreach: ${pipeline.synth}          # [suv]: the logs are the synthetic SUV's
    do:
      cmd: ddk synth --params params.yaml --out data/synth
      deps:
        - pipeline/synth
        - pipeline/artifacts
        - ddk/modelfile.py
        - pipeline/workers.py
        - ddk/config.py
        - ddk/channels.py
        - pipeline/channels.py
        - pipeline/cli/_common.py
        - pipeline/cli/synth.py
        - pipeline/config.py
        - pipeline/profile
        - pipeline/plan.py
      params:
        - synth
        - pipeline
        - ingest.logs
      outs:
        - data/synth

  ingest:
    foreach: ${pipeline.can}            # [can]: CAN logs, decoded with ingest.dbc
    do:
      cmd: >-
        ddk ingest --logs ${ingest.logs} --dbc ${ingest.dbc} --profile ${ingest.profile}
        --out data/ingested --params params.yaml
      deps:
        - ${ingest.logs}
        - ${ingest.dbc}
        - ${ingest.profile}
        - pipeline/ingest
        - pipeline/decode
        - pipeline/grid
        - pipeline/profile
        - pipeline/artifacts
        - pipeline/readers
        - pipeline/workers.py
        - pipeline/plan.py
        - ddk/config.py
        - ddk/modelfile.py
        - ddk/channels.py
        - pipeline/channels.py
        - pipeline/cli/_common.py
        - pipeline/cli/ingest.py
        - pipeline/config.py
      params:
        - ingest
        - pipeline
      outs:
        - data/ingested

  ingest_csv:
    foreach: ${pipeline.csv}            # [csv]: CSV logs, mapped by the profile's columns; no DBC (ingest.dbc: null)
    do:
      cmd: >-
        ddk ingest --logs ${ingest.logs} --profile ${ingest.profile}
        --out data/ingested --params params.yaml
      deps:
        - ${ingest.logs}
        - ${ingest.profile}
        - pipeline/ingest
        - pipeline/decode
        - pipeline/grid
        - pipeline/profile
        - pipeline/artifacts
        - pipeline/readers
        - pipeline/workers.py
        - pipeline/plan.py
        - ddk/config.py
        - ddk/modelfile.py
        - ddk/channels.py
        - pipeline/channels.py
        - pipeline/cli/_common.py
        - pipeline/cli/ingest.py
        - pipeline/config.py
      params:
        - ingest
        - pipeline
      outs:
        - data/ingested

  episodes:
    cmd: ddk episodes --ingested data/ingested --out data/episodes --params params.yaml
    deps:
      - data/ingested
      - pipeline/episodes
      - pipeline/artifacts
      - ddk/config.py
      - ddk/frames.py
      - ddk/modelfile.py
      - ddk/normalise.py
      - ddk/channels.py
      - pipeline/channels.py
      - pipeline/cli/_common.py
      - pipeline/cli/episodes.py
      - pipeline/config.py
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
        - ddk/input_lag.py
        - ddk/model.py
        - ddk/seed_mean.py
        - ddk/kinematics.py
        - ddk/model_config.py
        - ddk/mlp.py
        - ddk/koopman.py
        - ddk/losses.py
        - ddk/train.py
        - ddk/windows.py
        - pipeline/train.py
        - pipeline/artifacts
        - ddk/config.py
        - ddk/distributed.py
        - ddk/frames.py
        - ddk/modelfile.py
        - ddk/normalise.py
        - ddk/pose_readout.py
        - ddk/predictor.py
        - ddk/channels.py
        - pipeline/channels.py
        - pipeline/cli/_common.py
        - pipeline/cli/train.py
        - pipeline/config.py
        - pipeline/episodes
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
      cmd: ddk baseline ${item} --episodes data/episodes --out models/${item} --profile ${ingest.profile} --params params.yaml
      deps:
        - data/episodes
        - ${ingest.profile}
        - ddk/baselines
        - pipeline/baselines.py
        - pipeline/artifacts
        - ddk/bicycle.py
        - ddk/config.py
        - ddk/frames.py
        - ddk/kinematics.py
        - ddk/modelfile.py
        - ddk/normalise.py
        - ddk/pose_readout.py
        - ddk/predictor.py
        - ddk/channels.py
        - pipeline/channels.py
        - pipeline/decode
        - pipeline/cli/_common.py
        - pipeline/cli/baselines.py
        - pipeline/config.py
        - pipeline/profile
        - pipeline/episodes
      params:
        - baselines.${item}
      outs:
        - models/${item}

  evaluate:
    cmd: >-
      ddk evaluate --episodes data/episodes --models models
      --out results/evaluate --params params.yaml
    deps:                               # models: the folder; the command scores the models params.yaml lists
      - data/episodes
      - models
      - pipeline/evaluate.py
      - pipeline/plots.py
      - pipeline/artifacts
      - ddk/bicycle.py
      - ddk/config.py
      - ddk/frames.py
      - ddk/input_lag.py
      - ddk/koopman.py
      - ddk/mlp.py
      - ddk/model.py
      - ddk/seed_mean.py
      - ddk/kinematics.py
      - ddk/model_config.py
      - ddk/modelfile.py
      - ddk/normalise.py
      - ddk/pose_readout.py
      - ddk/predictor.py
      - ddk/registry.py
      - ddk/channels.py
      - pipeline/channels.py
      - pipeline/cli/_common.py
      - pipeline/cli/evaluate.py
      - pipeline/config.py
      - pipeline/episodes
      - ddk/baselines
    params:
      - evaluate
      - models
    outs:
      - results/evaluate/plots
      - results/evaluate/windows.csv
      - results/evaluate/summary.json
      - results/evaluate/eigenvalues.json
      - results/evaluate/ratios.json
      - results/evaluate/envelope.json
      - results/evaluate/manifest.json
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
    foreach: ${pipeline.can}            # CAN logs only: replayed onto a bus, scored on the stream
    do:
      cmd: >-
        ddk replay ${ingest.logs} --dbc ${ingest.dbc} --profile ${ingest.profile} --model models/ddk
        --episodes data/episodes --split test --no-live --out results/evaluate/replay --params params.yaml
      deps:
        - ${ingest.logs}
        - data/episodes
        - models/ddk
        - pipeline/replay
        - pipeline/artifacts
        - pipeline/evaluate.py
        - pipeline/decode
        - pipeline/grid
        - pipeline/ingest
        - pipeline/readers
        - ddk/config.py
        - ddk/frames.py
        - ddk/input_lag.py
        - ddk/koopman.py
        - ddk/mlp.py
        - ddk/model.py
        - ddk/seed_mean.py
        - ddk/kinematics.py
        - ddk/model_config.py
        - ddk/modelfile.py
        - ddk/normalise.py
        - ddk/pose_readout.py
        - ddk/predictor.py
        - ddk/registry.py
        - ddk/channels.py
        - pipeline/channels.py
        - pipeline/cli/_common.py
        - pipeline/cli/replay.py
        - pipeline/config.py
        - pipeline/profile
        - pipeline/plots.py
        - pipeline/episodes
        - pipeline/workers.py
      params:
        - replay
      outs:
        - results/evaluate/replay/manifest.json
      metrics:
        - results/evaluate/replay/summary.json:
            cache: false

  track:
    foreach: ${pipeline.track}          # the plant: suv (the synthetic SUV's own) | identified (the physics baseline, fitted to this car)
    do:
      cmd: >-
        ddk track --plant ${item} --physics models/physics --profile ${ingest.profile}
        --episodes data/episodes --model models/ddk --out results/evaluate/track --params params.yaml
      deps:
        - data/episodes
        - models/ddk
        - models/physics
        - ${ingest.profile}
        - pipeline/track
        - pipeline/artifacts
        - pipeline/plots.py
        - ddk/input_lag.py
        - ddk/readout.py
        - ddk/bicycle.py
        - ddk/baselines
        - ddk/mpc.py
        - ddk/mpc_linearised.py
        - ddk/mpc_problem.py
        - ddk/mpc_solver.py
        - ddk/ltv_mpc.py
        - ddk/pure_pursuit.py
        - ddk/config.py
        - ddk/frames.py
        - ddk/koopman.py
        - ddk/mlp.py
        - ddk/model.py
        - ddk/seed_mean.py
        - ddk/kinematics.py
        - ddk/model_config.py
        - ddk/modelfile.py
        - ddk/normalise.py
        - ddk/pose_readout.py
        - ddk/predictor.py
        - ddk/registry.py
        - ddk/channels.py
        - pipeline/channels.py
        - pipeline/cli/_common.py
        - pipeline/cli/track.py
        - pipeline/config.py
        - pipeline/profile
        - pipeline/plan.py
        - pipeline/episodes
        - pipeline/workers.py
        - pipeline/synth
        - pipeline/report
      params:
        - track
        - synth.recording       # with the sensor keys: what the SUV's controllers see (pipeline/track/sensors.py)
        - synth.ins_lever_arm
        - synth.lever_arm_declared
        - synth.vy_estimator
        - synth.vx_scale_error
        - synth.yaw_rate_bias
      outs:
        - results/evaluate/track/plots
        - results/evaluate/track/report.md
        - results/evaluate/track/manifest.json
      metrics:
        - results/evaluate/track/metrics.json:
            cache: false

  report:
    cmd: >-
      ddk report --evaluate results/evaluate --ingest-report data/ingested --models models
      --replay results/evaluate/replay --track results/evaluate/track
      --params params.yaml --out results/report
    deps:
      - params.yaml
      - ddk/config.py
      - pipeline/config.py
      - results/evaluate
      - data/ingested/report.json
      - data/ingested/manifest.json
      - data/episodes/report.json
      - models                          # the folder; the report shows the models params.yaml lists
      - pipeline/report
      - pipeline/artifacts
      - pipeline/plan.py
      - ddk/modelfile.py
      - ddk/predictor.py
      - ddk/channels.py
      - pipeline/channels.py
      - pipeline/cli/_common.py
      - pipeline/cli/report.py
    params:
      - pipeline
      - models
    outs:
      - results/report

  export:
    foreach: ${export.formats}          # [] (the default) runs nothing; [onnx, fmu]: models/ddk for other tools
    do:
      cmd: ddk export ${item} --model models/ddk --out results/export/ddk.${item}
      deps:
        - models/ddk
        - ddk/export
        - pipeline/artifacts
        - pipeline/cli/_common.py
        - pipeline/cli/export.py      # its mpc command (not a stage item) builds track's tracker: hence track's code below
        - ddk/bicycle.py
        - ddk/channels.py
        - ddk/config.py
        - ddk/frames.py
        - ddk/input_lag.py
        - ddk/kinematics.py
        - ddk/koopman.py
        - ddk/ltv_mpc.py
        - ddk/mlp.py
        - ddk/model.py
        - ddk/seed_mean.py
        - ddk/model_config.py
        - ddk/modelfile.py
        - ddk/mpc.py
        - ddk/mpc_linearised.py
        - ddk/mpc_problem.py
        - ddk/mpc_solver.py
        - ddk/normalise.py
        - ddk/pose_readout.py
        - ddk/predictor.py
        - ddk/pure_pursuit.py
        - ddk/readout.py
        - pipeline/channels.py
        - pipeline/config.py
        - pipeline/plan.py
        - pipeline/plots.py
        - pipeline/workers.py
        - pipeline/episodes
        - pipeline/profile
        - pipeline/report
        - pipeline/synth
        - pipeline/track
      outs:
        - results/export/ddk.${item}
