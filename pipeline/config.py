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
from typing import Annotated, Any, Literal, TypeVar

import yaml
from pydantic import Field

from ddk.config import Str, build, config
from pipeline.errors import ConfigError, InputError

T = TypeVar("T")

DEFAULT_PARAMS = Path("params.yaml")

# Section -> "module:class" of its config (imported only when needed: the schema, a test). Anything
# else in params.yaml is a typo the user should hear about. `baselines` holds one entry per model,
# checked by the baseline's kind when it is fitted; `report` takes no parameters.
SECTION_CONFIGS: dict[str, str | None] = {
    "pipeline": "pipeline.config:PipelineConfig",
    "models": "pipeline.config:ModelsConfig",
    "synth": "pipeline.synth.stage:SynthConfig",
    "ingest": "pipeline.ingest.stage:IngestConfig",
    "episodes": "pipeline.episodes.stage:EpisodesConfig",
    "model": "ddk.model:ModelConfig",
    "train": "ddk.train:TrainConfig",
    "evaluate": "pipeline.evaluate:EvaluateConfig",
    "report": None,
    "track": "pipeline.track:TrackConfig",
    "baselines": None,
    "replay": "pipeline.replay:ReplayConfig",
    "export": "pipeline.config:ExportConfig",
}
SECTIONS = tuple(SECTION_CONFIGS)


# A YAML list of at most one value ([] = the stage does not run)
_Suv = Annotated[tuple[Literal["suv"], ...], Field(max_length=1)]
_Can = Annotated[tuple[Literal["can"], ...], Field(max_length=1)]
_Csv = Annotated[tuple[Literal["csv"], ...], Field(max_length=1)]
_Plant = Annotated[tuple[Literal["suv", "identified"], ...], Field(max_length=1)]


@config(section="pipeline")
class PipelineConfig:
    """The `pipeline:` section: which stages the data call for (dvc.yaml's foreach lists; pipeline/plan.py checks them against the data)."""

    synth: _Suv = ("suv",)  # [suv]: the logs are the synthetic SUV's
    can: _Can = ("can",)  # [can]: CAN logs (decoded with ingest.dbc, replayed)
    csv: _Csv = ()  # [csv]: CSV logs (ingest.dbc: null)
    track: _Plant = ("suv",)  # [suv] the SUV's own, [identified] fitted to this car: the closed loop's plant

    def __post_init__(self) -> None:
        from pipeline.plan import declared

        try:  # the rules between the keys are plan's (one of can/csv, synth needs can, track suv needs synth)
            declared({"pipeline": {k: list(getattr(self, k)) for k in ("synth", "can", "csv", "track")}}, where="<params>")
        except ConfigError as exc:
            raise ConfigError(str(exc).removeprefix("<params>: ")) from None


@config(section="models")
class ModelsConfig:
    """The `models:` section: which models the pipeline trains and compares (dvc.yaml's foreach lists)."""

    koopman: tuple[Str, ...] = ("ddk", "ddk_paper", "wddk", "deepedmd", "lran")  # ddk train --variant NAME
    baselines: tuple[Str, ...] = ("edmdc", "physics", "constant_velocity")  # ddk baseline NAME


def model_names(path: Path | None) -> list[str]:
    """The models the pipeline makes, in the order evaluate scores them: `models.koopman`, then `models.baselines`
    (what evaluate and the report read instead of a list in dvc.yaml, so that the list is params.yaml's alone)."""
    cfg = build_section(ModelsConfig, path, "models")
    return [*cfg.koopman, *cfg.baselines]


@config(section="export")
class ExportConfig:
    """The `export:` section: which exports of models/ddk the optional export stage writes (dvc.yaml's foreach list)."""

    formats: tuple[Literal["onnx", "fmu"], ...] = ()  # [] = the stage does not run; results/export/ddk.<format>


def section_class(section: str) -> type | None:
    """The config class of a params section (None: no single class)."""
    import importlib

    spec = SECTION_CONFIGS[section]
    if spec is None:
        return None
    module, name = spec.split(":")
    return getattr(importlib.import_module(module), name)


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
    """The config of one section, the one way every command builds its own: the params file's values (or `mapping`,
    where the command has merged them itself: train, a variant's keys over the section's), then `overrides`
    (command-line options; None values are left out)."""
    values = dict(read_section(path, section) if mapping is None else mapping)
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return build(cls, values, f"{path or 'built-in defaults'}: {section}")


def params_json_schema() -> dict[str, Any]:
    """JSON Schema of params.yaml, for editors (docs/params.schema.json is this, written out by `write_json_schema`).

    Built from the section configs themselves, so it cannot drift from what the stages check.
    """
    import dataclasses

    from pydantic import TypeAdapter

    defs: dict[str, Any] = {}
    properties: dict[str, Any] = {}
    for section in SECTIONS:
        cls = section_class(section)
        if cls is None or not hasattr(cls, "__pydantic_validator__"):
            properties[section] = {"type": "object", "description": _SECTION_NOTES.get(section, f"see {SECTION_CONFIGS[section]}")}
            if section == "report":
                properties[section]["additionalProperties"] = False
            continue
        schema = TypeAdapter(cls).json_schema(ref_template="#/$defs/{model}")
        defs.update(schema.pop("$defs", {}))
        if section == "train":  # per-variant overrides of the keys above: any subset of the section
            overrides = {k: v for k, v in schema["properties"].items()}
            schema["properties"]["variants"] = {
                "type": "object",
                "description": "per-variant overrides (ddk train --variant NAME): any keys of this section",
                "additionalProperties": {"type": "object", "properties": overrides, "additionalProperties": False},
            }
        schema.setdefault("description", (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else "")
        assert dataclasses.is_dataclass(cls)
        properties[section] = schema
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "ddk params.yaml",
        "description": "One section per pipeline stage (dvc.yaml reads the paths; docs/tuning.md says why each value).",
        "type": "object",
        "properties": properties,
        "additionalProperties": False,
        "$defs": defs,
    }


_SECTION_NOTES = {
    "baselines": "one entry per comparison model: the key names models/<key>, `kind` (default: the key) picks the fitter "
    "(edmdc: ddk.baselines.edmdc.EdmdcConfig + pipeline.baselines.WindowConfig keys; physics: ddk.baselines.physics.PhysicsConfig "
    "keys or `profile`; constant_velocity: none)",
    "report": "no parameters; its inputs are dvc.yaml paths",
}


def write_json_schema(path: str | Path) -> None:
    import json

    Path(path).write_text(json.dumps(params_json_schema(), indent=2, sort_keys=True) + "\n")


__all__ = [
    "DEFAULT_PARAMS",
    "SECTIONS",
    "SECTION_CONFIGS",
    "ModelsConfig",
    "PipelineConfig",
    "build_section",
    "params_json_schema",
    "read_params",
    "read_section",
    "resolve_params",
    "section_class",
    "write_json_schema",
]


if __name__ == "__main__":  # python -m pipeline.config docs/params.schema.json
    import sys

    write_json_schema(sys.argv[1] if len(sys.argv) > 1 else "docs/params.schema.json")
