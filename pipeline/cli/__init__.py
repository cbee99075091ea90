"""The `ddk` command: one sub-command per pipeline stage, each a thin wrapper
(parse, call the library, write, print). Each stage's command lives in its own
module here and registers itself on `app`.

Only the invoked sub-command's module is imported (the others pull in torch,
python-can, scipy...: seconds of start-up per DVC stage); `ddk --help`, an
unknown command, or a caller that is not the console script import them all.
"""

from __future__ import annotations

import importlib
import sys

from pipeline.cli._common import app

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
}


def _modules(argv: list[str]) -> list[str]:
    invoked = argv[0].endswith(("ddk", "ddk.exe")) or argv[0].endswith("__main__.py")
    command = next((a for a in argv[1:] if not a.startswith("-")), None)
    if invoked and command in COMMANDS and "--help" not in argv:
        return [COMMANDS[command]]
    return list(dict.fromkeys(COMMANDS.values()))


for _name in _modules(sys.argv):
    importlib.import_module(f"pipeline.cli.{_name}")

__all__ = ["app"]
