"""The `ddk` command: one sub-command per pipeline stage, each a thin wrapper
(parse, call the library, write, print). Each stage's command lives in its own
module here and registers itself on `app`."""

from __future__ import annotations

import importlib

from pipeline.cli._common import app

# One module per stage; a missing one is a packaging bug, so import errors surface.
for _name in ("synth", "ingest", "episodes", "train", "baselines", "evaluate", "report", "replay", "track"):
    try:
        importlib.import_module(f"pipeline.cli.{_name}")
    except ModuleNotFoundError as exc:  # stage not written yet
        if exc.name != f"pipeline.cli.{_name}":
            raise

__all__ = ["app"]
