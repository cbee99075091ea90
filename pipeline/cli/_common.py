"""What every stage command shares: the typer app, params loading, error reporting."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import typer
import yaml
from rich.console import Console

from ddk.registry import ModelLoadError
from pipeline.errors import ConfigError, InputError, PipelineError

app = typer.Typer(
    name="ddk",
    help="Vehicle logs -> DDK linear vehicle model -> evaluation and DDK-MPC tracking.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(stderr=True)


@app.callback()
def _main() -> None:
    """Vehicle logs -> DDK linear vehicle model -> evaluation and DDK-MPC tracking."""
    # A callback keeps `ddk` a group of sub-commands even when only one is imported (see __init__).


F = TypeVar("F", bound=Callable[..., Any])


def load_params(path: Path, section: str) -> dict:
    """The `section` mapping of a params.yaml file (empty mapping if absent)."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except FileNotFoundError:
        raise InputError(path, "params file not found") from None
    except yaml.YAMLError as exc:
        raise InputError(path, f"not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise InputError(path, "params file must be a mapping of sections")
    sec = data.get(section, {}) or {}
    if not isinstance(sec, dict):
        raise InputError(path, f"section {section!r} must be a mapping")
    return sec


def stage(func: F) -> F:
    """Turn pipeline errors into a one-line message and a non-zero exit code."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except PipelineError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise typer.Exit(exc.exit_code) from None
        except ModelLoadError as exc:  # ddk cannot import pipeline.errors; same treatment
            print(f"error: {exc}", file=sys.stderr)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


def build_config(cls: type, mapping: dict, where: str) -> Any:
    """Build a frozen config dataclass from a params mapping; unknown keys are an error."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown parameter(s) {', '.join(unknown)} (known: {', '.join(sorted(names))})")
    try:
        return cls(**mapping)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def load_models(dirs: list[Path], command: str) -> dict:
    """Model directories -> {directory name: Predictor}; names must be unique (they key the metrics)."""
    from ddk.registry import load_model

    models: dict = {}
    for d in dirs:
        if d.name in models:
            raise ConfigError(f"{command}: two model directories are named {d.name!r}")
        models[d.name] = load_model(d)  # a ModelLoadError names the file; `stage` prints it
    return models
