"""The sub-commands of `ddk`, each registered on the app by importing its (light) module."""

from __future__ import annotations

import importlib

# command name -> module under pipeline.cli
COMMANDS: dict[str, str] = {
    "synth": "synth",
    "ingest": "ingest",
    "episodes": "episodes",
    "train": "train",
    "baseline": "baselines",
    "evaluate": "evaluate",
    "report": "report",
    "replay": "replay",
    "track": "track",
    "init": "init",
    "profile": "profile",
    "demo-car": "demo_car",
    "export": "export",
}


def register() -> None:
    for module in COMMANDS.values():
        importlib.import_module(f"pipeline.cli.{module}")


__all__ = ["COMMANDS", "register"]
