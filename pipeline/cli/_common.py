"""What every stage command shares: the typer app, error reporting, params loading, model loading.

Start-up stays light: this module and every command module import only the standard library,
typer, rich and small pipeline modules at the top; each command imports the library it calls
inside its body. So `ddk --help` and `ddk ingest` never import torch (`ddk train` does, when it runs).
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, TypeVar, cast

import typer
from rich.console import Console

from pipeline.errors import DdkError

if TYPE_CHECKING:
    from ddk.predictor import Predictor

app = typer.Typer(
    name="ddk",
    help="Vehicle logs -> DDK linear vehicle model -> evaluation and DDK-MPC tracking.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(stderr=True)

EXIT_ERROR = 2  # bad input, config, model file, or an OSError on a stage's input or output
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT), as a shell reports it


@app.callback()
def _main() -> None:
    """Vehicle logs -> DDK linear vehicle model -> evaluation and DDK-MPC tracking."""
    # A callback keeps `ddk` a group of sub-commands even when only one is registered.


F = TypeVar("F", bound=Callable[..., Any])


def one_line(text: str) -> str:
    """A message on one line (a multi-line library message joined with '; ')."""
    return "; ".join(part.strip() for part in str(text).splitlines() if part.strip())


def describe_os_error(exc: OSError) -> str:
    """'<file>: <what the OS said>' where the error names a file, else the error's own text."""
    what = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is not None:
        where = f"{exc.filename} -> {exc.filename2}" if exc.filename2 is not None else str(exc.filename)
        return f"{where}: {what}"
    return str(exc) or what


def fail(message: str, code: int = EXIT_ERROR) -> NoReturn:
    print(f"error: {one_line(message)}", file=sys.stderr)
    raise typer.Exit(code)


INTERRUPT_REPORTED = False  # `main` prints the line itself only when no command did


def interrupted(message: str = "interrupted") -> NoReturn:
    global INTERRUPT_REPORTED
    INTERRUPT_REPORTED = True
    print(message, file=sys.stderr)
    raise typer.Exit(EXIT_INTERRUPTED)


@contextmanager
def reported_errors() -> Iterator[None]:
    """Bad input (any DdkError), an OSError on a file, or Ctrl-C -> one line and an exit code, never a traceback."""
    try:
        yield
    except DdkError as exc:
        fail(str(exc), exc.exit_code)
    except OSError as exc:
        fail(describe_os_error(exc))
    except KeyboardInterrupt:
        interrupted()


def stage(func: F) -> F:
    """The command body runs inside `reported_errors`."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with reported_errors():
            return func(*args, **kwargs)

    return cast(F, wrapper)  # functools.wraps keeps func's signature (typer reads it)


# Every stage's --params, with one rule (pipeline.config.resolve_params).
ParamsOption = Annotated[
    Path | None,
    typer.Option("--params", help="params.yaml (must exist if given; default ./params.yaml if present, else the built-in defaults)."),
]


def params_file(path: Path | None) -> Path | None:
    """The params file to read (None: the built-in defaults, said in one line)."""
    from pipeline.config import resolve_params

    found = resolve_params(path)
    if found is None:
        console.print("no --params and no ./params.yaml: using the built-in defaults (those of the shipped params.yaml)")
    return found


def load_params(path: Path | None, section: str) -> dict:
    """The `section` mapping of a params file (empty mapping if the file is None or lacks the section)."""
    from pipeline.config import read_section

    return read_section(path, section)


def load_models(dirs: list[Path], command: str) -> dict[str, Predictor]:
    """Model directories -> {directory name: Predictor}, each a sealed, intact model folder (the artifacts layer)."""
    from pipeline.artifacts.models import load_models as load

    return load(dirs, command)  # a ModelFileError / InputError names the file; `stage` prints it
