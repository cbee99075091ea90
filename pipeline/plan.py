"""Which stages the data call for: params.yaml's `pipeline:` section, derived, checked and explained.

DVC decides which stages exist when it reads dvc.yaml, from params alone: a stage under
`foreach: ${pipeline.X}` runs once per entry of pipeline.X and not at all for `[]`.

    pipeline:
      synth: [suv]      # the logs are the synthetic SUV's (the synth stage makes them)
      can: [can]        # CAN logs: ingest decodes them with ingest.dbc; replay puts them on a bus
      csv: []           # CSV logs: ingest maps the profile's columns (no DBC: ingest.dbc null)
      track: [suv]      # the closed loop's plant: suv (the SUV's true plant) | identified | (none: [])

`derive` says what the data call for (used by `ddk init`, which writes the section);
`check` compares the declared section with it and raises a one-line ConfigError naming
the key and the value to set (called where the data are first seen: synth, ingest,
track); `explain` gives every stage with whether it runs and why, for the report.

The section describes what `dvc repro` runs, so it is checked only there: `check_stage` checks
when DVC runs the command as a stage (DVC sets DVC_STAGE, e.g. `ingest@can`, in every stage
command's environment) and never for a command a person types with explicit paths, which runs
on those paths whatever the project's pipeline section says.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.config import read_params
from pipeline.errors import ConfigError

KEYS: tuple[str, ...] = ("synth", "can", "csv", "track")
VALUES: dict[str, tuple[str, ...]] = {"synth": ("suv",), "can": ("can",), "csv": ("csv",), "track": ("suv", "identified")}
PLANT_MODEL = "physics"  # the baseline an identified plant is built from (models/<this>)
_FIX = "(`ddk init` writes the pipeline section for a dataset)"


@dataclass(frozen=True)
class Pipeline:
    """The declared `pipeline:` section."""

    synth: bool
    can: bool
    csv: bool
    track: str | None  # "suv", "identified" or None

    @property
    def data(self) -> str:
        return "synthetic" if self.synth else ("can" if self.can else "csv")

    def as_params(self) -> dict[str, list[str]]:
        return {
            "synth": ["suv"] if self.synth else [],
            "can": ["can"] if self.can else [],
            "csv": ["csv"] if self.csv else [],
            "track": [self.track] if self.track else [],
        }


def declared(params: Mapping[str, Any], where: str = "params.yaml") -> Pipeline:
    """The `pipeline:` section of a params mapping, checked on its own."""
    sec = params.get("pipeline")
    if not isinstance(sec, Mapping):
        raise ConfigError(f"{where}: no pipeline: section (which stages the data call for) {_FIX}")
    unknown = sorted(set(sec) - set(KEYS))
    if unknown:
        raise ConfigError(f"{where}: pipeline: unknown key(s) {', '.join(unknown)} (known: {', '.join(KEYS)})")
    vals: dict[str, list[str]] = {}
    for key in KEYS:
        v = sec.get(key, [])
        if not isinstance(v, list) or len(v) > 1 or any(x not in VALUES[key] for x in v):
            allowed = " or ".join(f"[{x}]" for x in VALUES[key])
            raise ConfigError(f"{where}: pipeline.{key} must be {allowed} or [], not {v!r}")
        vals[key] = v
    p = Pipeline(bool(vals["synth"]), bool(vals["can"]), bool(vals["csv"]), vals["track"][0] if vals["track"] else None)
    if p.can == p.csv:
        raise ConfigError(f"{where}: pipeline: exactly one of can: [can] (CAN logs) and csv: [csv] (CSV logs) is needed {_FIX}")
    if p.synth and not p.can:
        raise ConfigError(f"{where}: pipeline.synth: the synthetic SUV writes CAN logs, so pipeline.can must be [can]")
    if p.track == "suv" and not p.synth:
        raise ConfigError(
            f"{where}: pipeline.track: [suv] drives the synthetic SUV's plant, but the logs are not the synthetic SUV's; "
            "use [identified] (a plant fitted to this car) or []"
        )
    return p


def log_kind(logs: Sequence[Path]) -> str:
    """'can' where there are CAN logs (tables beside them are a drive's other sources, e.g. a GNSS/INS export),
    'csv' where every log is a table."""
    from pipeline.readers import kind_of

    kinds = {kind_of(p) for p in logs}
    return "can" if "can" in kinds else "csv"


def derive(kind: str, synthetic: bool, baselines: Sequence[str]) -> Pipeline:
    """What a dataset calls for: its log kind ('can' | 'csv'), whether it is the synthetic SUV's,
    and the comparison models trained (an identified plant needs the physics baseline)."""
    if synthetic:
        return Pipeline(True, True, False, "suv")
    return Pipeline(False, kind == "can", kind == "csv", "identified" if PLANT_MODEL in baselines else None)


def check(params: Mapping[str, Any], log_files: Sequence[Path] | None = None, where: str = "params.yaml") -> Pipeline:
    """The declared section against the data: the logs' kind, the DBC, the plant's model."""
    sec = params.get("pipeline")
    if log_files and isinstance(sec, Mapping):  # the data's kind first: the most basic contradiction is the one to name
        kind = log_kind(log_files)
        if kind == "csv" and sec.get("can"):
            raise ConfigError(f"{where}: ingest.logs are CSV tables but pipeline.can is [can]; set can: [], csv: [csv] {_FIX}")
        if kind == "can" and sec.get("csv"):
            raise ConfigError(f"{where}: ingest.logs are CAN logs but pipeline.csv is [csv]; set can: [can], csv: [] {_FIX}")
    p = declared(params, where)
    ingest = params.get("ingest") or {}
    if p.csv and ingest.get("dbc") is not None:
        raise ConfigError(f"{where}: pipeline.csv: CSV logs are mapped by column and read no DBC; set ingest.dbc: null")
    if p.can and ingest.get("dbc") is None:
        raise ConfigError(f"{where}: pipeline.can: CAN logs are decoded with a DBC, but ingest.dbc is null")
    if p.track == "identified":
        baselines = ((params.get("models") or {}).get("baselines")) or []
        if PLANT_MODEL not in baselines:
            raise ConfigError(f"{where}: pipeline.track: [identified] is built from the {PLANT_MODEL} baseline; add it to models.baselines")
    return p


def explain(params: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Every stage of dvc.yaml with whether it runs for these params and why: [{stage, runs, why}]."""
    p = declared(params)
    ingest = params.get("ingest") or {}
    models = params.get("models") or {}
    koopman, baselines = list(models.get("koopman") or []), list(models.get("baselines") or [])
    logs = ingest.get("logs")
    rows: list[dict[str, Any]] = [
        {
            "stage": "synth",
            "runs": p.synth,
            "why": "the logs are the synthetic SUV's (pipeline.synth)" if p.synth else f"the logs ({logs}) are the user's, not simulated",
        },
        {
            "stage": "ingest",
            "runs": True,
            "why": (f"CAN logs decoded with the DBC {ingest.get('dbc')}" if p.can else "CSV logs mapped by the profile's columns (no DBC)"),
        },
        {"stage": "episodes", "runs": True, "why": "always"},
        *({"stage": f"train@{m}", "runs": True, "why": "models.koopman"} for m in koopman),
        *({"stage": f"baseline@{m}", "runs": True, "why": "models.baselines"} for m in baselines),
        {"stage": "evaluate", "runs": True, "why": "always"},
        {
            "stage": "replay",
            "runs": p.can,
            "why": "CAN logs: replayed onto a bus, streaming evaluation against batch" if p.can else "CSV logs carry no CAN frames to replay",
        },
        {"stage": "track", "runs": p.track is not None, "why": _track_why(p.track)},
        {"stage": "report", "runs": True, "why": "always"},
    ]
    return rows


def _track_why(plant: str | None) -> str:
    if plant == "suv":
        return "closed loop on the synthetic SUV's true plant (the simulator)"
    if plant == "identified":
        return f"closed loop on an identified plant: the {PLANT_MODEL} baseline fitted to this car's training split (not the real car)"
    return f"no plant for this car (pipeline.track: []; [identified] needs the {PLANT_MODEL} baseline)"


def check_file(params_path: str | Path, log_files: Sequence[Path] | None = None) -> Pipeline | None:
    """`check` on a params file that has a pipeline: section (a stage run by dvc.yaml); None when it has none
    (a command run on its own, outside the pipeline) or the file does not exist. The file is read as every
    stage reads it (`pipeline.config.read_params`): a broken one is that one-line error."""
    path = Path(params_path)
    if not path.is_file():
        return None
    data = read_params(path)
    if "pipeline" not in data:
        return None
    return check(data, log_files, where=str(path))


def dvc_stage() -> str | None:
    """The dvc.yaml stage this command runs as (DVC >= 3.49 sets DVC_STAGE for every stage command); None when
    a person ran it."""
    return os.environ.get("DVC_STAGE") or None


def check_stage(params_path: str | Path | None, log_files: Sequence[Path] | None = None) -> Pipeline | None:
    """`check_file` when DVC runs this command as a stage; None for a command run by hand (no plan to keep)."""
    if params_path is None or dvc_stage() is None:
        return None
    return check_file(params_path, log_files)
