"""The artifacts layer: one typed reader and writer per stage output (docs/contracts.md is its documentation).

Every stage output is a folder written whole into a temporary folder under a lock,
sealed by `manifest.json` (every file's sha256, size, rows) and renamed into place
(`folder`). Consumers read only what a manifest lists, each file checked.

  folder      FolderWriter / StageFolder / AtomicFile: atomic writes, locks, manifests, checked reads
  validity    the one rule for episodes and windows (contiguous, finite, windows inside episodes)
  synth       the synthetic SUV's logs, DBC, profile, truth and recording.json
  ingested    the ingest stage's logs and report
  episodes    splits, normalisation, evaluation windows
  models      model folders (the files inside are ddk's format) and what the report shows of them
  results     typed metrics (`Metrics`) and the pydantic base of the result files
  evaluation  metrics, summary, eigenvalues, per-step curves, plots
  replay      the streaming evaluation's summary
  tracking    closed-loop runs and Table IX (aggregated once)

Submodules are imported by name (`from pipeline.artifacts import episodes`), so a
stage pulls in only what it reads.
"""
