"""params.yaml: reading it, the one rule for a missing file, and building a section's config.

The rule, the same for every stage:
- `--params FILE` given: FILE must exist and parse, else a one-line error (exit 2).
- no `--params`: ./params.yaml if it exists, else the built-in defaults, which equal the shipped
  params.yaml (a test holds them equal), and the CLI says so in one line.

Each section is built into its config (`build_section`): unknown keys, wrong types, ranges and
vector lengths are a ConfigError naming the file and the key.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from ddk.config import build
from pipeline.errors import ConfigError, InputError

T = TypeVar("T")

DEFAULT_PARAMS = Path("params.yaml")

# The sections params.yaml may hold; anything else is a typo the user should hear about.
SECTIONS = ("pipeline", "models", "synth", "ingest", "episodes", "model", "train", "evaluate", "report", "track", "baselines", "replay")


def resolve_params(path: Path | None) -> Path | None:
    """The params file a stage reads: the given one (must exist), else ./params.yaml if present, else None (defaults)."""
    if path is not None:
        path = Path(path)
        if not path.exists():
            raise InputError(path, "params file not found")
        return path
    return DEFAULT_PARAMS if DEFAULT_PARAMS.is_file() else None


def read_params(path: Path | None) -> dict[str, Any]:
    """The whole params file as {section: mapping}; {} for None (built-in defaults)."""
    if path is None:
        return {}
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(path, "params file not found") from None
    except IsADirectoryError:
        raise InputError(path, "is a folder, not a params file") from None
    except UnicodeDecodeError:
        raise InputError(path, "not a text file (params.yaml is YAML)") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(path, f"not valid YAML ({str(exc).splitlines()[0]})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise InputError(path, "params file must be a mapping of sections")
    unknown = sorted(str(k) for k in set(data) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"{path}: unknown section(s) {', '.join(unknown)} (known: {', '.join(SECTIONS)})")
    return data


def read_section(path: Path | None, section: str) -> dict[str, Any]:
    """The `section` mapping of a params file (empty if the file or the section is absent)."""
    sec = read_params(path).get(section) or {}
    if not isinstance(sec, dict):
        raise ConfigError(f"{path}: section {section!r} must be a mapping, not {type(sec).__name__}")
    return dict(sec)


def build_section(
    cls: Callable[..., T], path: Path | None, section: str, overrides: Mapping[str, Any] | None = None, mapping: Mapping[str, Any] | None = None
) -> T:
    """The config of one section: params values, then `overrides` (command-line options; None values are left out)."""
    values = dict(read_section(path, section) if mapping is None else mapping)
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return build(cls, values, f"{path or 'built-in defaults'}: {section}")


__all__ = ["DEFAULT_PARAMS", "SECTIONS", "build_section", "read_params", "read_section", "resolve_params"]
