"""The `ddk` command: one sub-command per pipeline stage, each a thin wrapper
(parse, call the library, write, print). Each stage's command lives in its own
module here and registers itself on `app`.

Every command module is light at import (see `_common`): `ddk --help` lists all
commands without importing torch, and `ddk ingest` pays only for what ingest uses.
`main` is the console script: Ctrl-C at any moment, start-up imports included,
ends in one line and exit code 130.
"""

from __future__ import annotations

import sys
from typing import Any

EXIT_INTERRUPTED = 130


def main() -> None:
    """Entry point of the `ddk` console script (and `python -m pipeline`)."""
    try:
        from pipeline.cli._commands import register
        from pipeline.cli._common import app

        register()
        app()
    except KeyboardInterrupt:  # during the start-up imports (inside a command, `stage` reports it)
        print("interrupted", file=sys.stderr)
        _exit_interrupted()
    except SystemExit as exc:  # typer turns a Ctrl-C while it parses the arguments into a silent exit 130
        if exc.code == EXIT_INTERRUPTED:
            if not _interrupt_reported():
                print("interrupted", file=sys.stderr)
            _exit_interrupted()
        raise


def _exit_interrupted() -> None:
    """Exit 130 without the interpreter's finalisation. A Ctrl-C can land inside a C extension's work (numba
    compiling, say) whose finalisers would then print 'Exception ignored in ...' after our one line. Stage
    outputs are atomic and pool workers die with their parent, so nothing is left that finalisation would tidy."""
    import os

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken stream: nothing more can be said on it
            pass
    os._exit(EXIT_INTERRUPTED)


def _interrupt_reported() -> bool:
    common = sys.modules.get("pipeline.cli._common")
    return bool(common is not None and getattr(common, "INTERRUPT_REPORTED", False))


def __getattr__(name: str) -> Any:
    if name == "app":  # `from pipeline.cli import app` (tests, typer's CliRunner): every command registered
        from pipeline.cli._commands import register
        from pipeline.cli._common import app

        register()
        return app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["app", "main"]
