"""Profiles a user can start from: draft one from a CSV export or a DBC, check one against a log.

`draft_from_csv` reads a CSV's header and a sample of its rows; `draft_from_dbc` reads a
DBC's messages and signals with their units. Both guess which column or signal feeds
each channel from names and units (a guess is marked `# guess: why` in the YAML), give
unit scales, and write every key a profile needs; what cannot be guessed (the car's
mass, axle distances) is written `null` with a `# fill in` note. The YAML is a draft: a
person reads it, fixes the guesses, and runs `ddk profile check` on a log.

`check` ingests whatever `ddk ingest` takes (a log, a folder of logs, a drive folder of several
sources, a folder of drives) with the profile into a scratch folder, as ingest does, and reports
per drive: coverage per channel and per source, each table source's clock offset (and, estimated,
its correlation), the frames and rows dropped by reason (a time that is not a number among them),
the share of the drive's span the rows cover, and every yaw jump of more than `YAW_JUMP` rad in
one 20 ms step (a wrapped heading that was not unwrapped shows up here).
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.channels import STATE
from pipeline.errors import InputError

YAW_JUMP = 0.5  # [rad] per 20 ms step: no car turns that fast (25 rad/s)
DEG = math.pi / 180.0

# channel -> name patterns (regular expressions on a lower-cased, separator-normalised name), best first
PATTERNS: dict[str, tuple[str, ...]] = {
    "time": (r"^(time|timestamp|t)(_s|_sec)?$", r"time", r"^t_"),
    "x": (r"east", r"^(pos_)?x(_m)?$", r"easting", r"pos.*x"),
    "y": (r"north", r"^(pos_)?y(_m)?$", r"northing", r"pos.*y"),
    "yaw": (r"heading", r"^yaw(_rad|_deg)?$", r"^psi", r"course"),
    "vx": (r"(speed|vel|v)_?(long|lon|x|fwd|forward)", r"^vx", r"^speed(_mps|_kph|_kmh)?$", r"forward"),
    "vy": (r"(speed|vel|v)_?(lat|y|side)", r"^vy", r"lateral.*(speed|vel)"),
    "yaw_rate": (r"yaw_?rate", r"gyro_?z", r"^r(_dps|_rps)?$", r"turn_?rate"),
    "steer": (r"steer", r"road_?wheel", r"wheel_?angle", r"^delta"),
    "throttle": (r"throttle", r"accel_?pedal", r"gas"),
    "brake": (r"brake", r"^bp"),
    "accel": (r"^ax$", r"accel_?cmd", r"long_?acc"),
}


def _norm(name: str) -> str:
    s = re.sub(r"([a-z])([A-Z])", r"\1_\2", name)
    return re.sub(r"[^a-z0-9]+", "_", s.lower()).strip("_")


def unit_of(name: str, unit: str | None = None) -> str | None:
    """A unit from an explicit unit string or the name's suffix: m, s, rad, deg, m/s, km/h, rad/s, deg/s, %, kPa, bar."""
    u = (unit or "").strip().lower().replace(" ", "")
    table = {
        "m": "m", "s": "s", "rad": "rad", "deg": "deg", "°": "deg", "m/s": "m/s", "km/h": "km/h", "kph": "km/h",
        "rad/s": "rad/s", "deg/s": "deg/s", "°/s": "deg/s", "%": "%", "kpa": "kPa", "bar": "bar", "mpa": "MPa", "m/s^2": "m/s^2", "m/s2": "m/s^2",
    }  # fmt: skip
    if u in table:
        return table[u]
    n = _norm(name)
    for suffix, un in (
        ("_mps", "m/s"), ("_kph", "km/h"), ("_kmh", "km/h"), ("_dps", "deg/s"), ("_degps", "deg/s"), ("_rps", "rad/s"),
        ("_rad", "rad"), ("_deg", "deg"), ("_pct", "%"), ("_percent", "%"), ("_kpa", "kPa"), ("_bar", "bar"),
        ("_mpa", "MPa"), ("_mps2", "m/s^2"), ("_m", "m"), ("_s", "s"),
    ):  # fmt: skip
        if n.endswith(suffix):
            return un
    return None


# unit -> scale into the pipeline's SI channel unit
SCALE = {"deg": DEG, "deg/s": DEG, "km/h": 1 / 3.6, "m": 1.0, "m/s": 1.0, "rad": 1.0, "rad/s": 1.0, "s": 1.0, "m/s^2": 1.0}


@dataclass
class Source:
    name: str  # CSV column or Message.Signal
    unit: str | None
    low: float | None = None  # observed (CSV) or declared (DBC) range
    high: float | None = None


@dataclass
class Draft:
    """A drafted profile: the mapping and its guesses, rendered by `to_yaml`."""

    name: str
    sources: list[Source]
    chosen: dict[str, Source] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)  # channel -> why (a guess)
    time_column: str | None = None
    from_csv: bool = True
    vehicle: dict[str, Any] = field(default_factory=dict)


def _guess(sources: Sequence[Source], channel: str, taken: set[str]) -> Source | None:
    for pat in PATTERNS[channel]:
        for src in sources:
            if src.name in taken:
                continue
            short = _norm(src.name.split(".", 1)[-1])
            if re.search(pat, short):
                return src
    return None


def _assign(d: Draft) -> None:
    taken: set[str] = set()
    order = ["time", "yaw_rate", "vx", "vy", "x", "y", "yaw", "steer", "throttle", "brake", "accel"] if d.from_csv else [
        "yaw_rate", "vx", "vy", "x", "y", "yaw", "steer", "throttle", "brake", "accel"
    ]  # fmt: skip
    for ch in order:
        src = _guess(d.sources, ch, taken)
        if src is not None:
            d.chosen[ch] = src
            taken.add(src.name)
            d.notes[ch] = f"guess: name {src.name!r}" + (f", unit {src.unit}" if src.unit else ", no unit found")
    if d.from_csv and "time" in d.chosen:
        d.time_column = d.chosen.pop("time").name
        d.notes.pop("time", None)


def read_csv_head(path: str | Path, rows: int = 20000) -> tuple[list[str], np.ndarray]:
    """Header (a leading '#' stripped) and up to `rows` numeric rows (NaN where a cell is not a number)."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8", errors="replace") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            body = [r for _, r in zip(range(rows), reader)]
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    if not header:
        raise InputError(path, "empty CSV (no header)")
    header = [h.strip() for h in header]
    if header[0].startswith("#"):
        header[0] = header[0].lstrip("#").strip()
    data = np.full((len(body), len(header)), np.nan)
    for i, r in enumerate(body):
        for j, v in enumerate(r[: len(header)]):
            try:
                data[i, j] = float(v)
            except ValueError:
                pass
    return header, data


def draft_from_csv(path: str | Path, name: str | None = None) -> Draft:
    header, data = read_csv_head(path)
    sources = []
    for j, col in enumerate(header):
        v = data[:, j][np.isfinite(data[:, j])] if len(data) else np.array([])
        sources.append(Source(col, unit_of(col), float(v.min()) if len(v) else None, float(v.max()) if len(v) else None))
    d = Draft(name or Path(path).stem, sources, from_csv=True)
    _assign(d)
    return d


def draft_from_dbc(path: str | Path, name: str | None = None) -> Draft:
    from pipeline.decode.plan import load_dbc

    db = load_dbc(path)
    sources = [
        Source(
            f"{m.name}.{s.name}",
            unit_of(s.name, s.unit),
            None if s.minimum is None else float(s.minimum),
            None if s.maximum is None else float(s.maximum),
        )
        for m in db.messages
        for s in m.signals
    ]
    d = Draft(name or Path(path).stem, sources, from_csv=False)
    _assign(d)
    return d


def _fmt(v: float) -> str:
    return repr(float(v)) if v is not None else "null"


def to_yaml(d: Draft, vehicle: dict[str, float] | None = None) -> str:
    """The draft as a v2 profile YAML with every key present and each guess marked."""
    vehicle = {**d.vehicle, **(vehicle or {})}
    key = "columns" if d.from_csv else "signals"
    lines = [
        f"# Vehicle profile drafted by `ddk profile init` from {'a CSV export' if d.from_csv else 'a DBC'}: check every `guess`,",
        "# fill in every null, then `ddk profile check` it on a log. Schema: docs/contracts.md (Vehicle profile).",
        f"name: {d.name}",
    ]
    steer = d.chosen.get("steer")
    road = steer is not None and bool(re.search(r"road|wheel_?angle|delta", _norm(steer.name))) and "steer_wheel" not in _norm(steer.name)
    lon = "accel" if "accel" in d.chosen and not ("throttle" in d.chosen and "brake" in d.chosen) else "pedal"
    lines.append(f"longitudinal: {lon}                # pedal (signed, throttle +, brake -) | accel [m/s^2]")
    lines.append(
        f"steer_is: {'road_wheel' if road else 'steering_wheel'}"
        + ("          # guess: the steer source's name says road wheel" if road else "      # guess: steering_wheel | road_wheel")
    )
    steer_scale = SCALE.get(steer.unit or "", 1.0) if steer is not None else 1.0
    srange = None
    if steer is not None and steer.low is not None and steer.high is not None:
        m = max(abs(steer.low), abs(steer.high)) * steer_scale
        srange = (-m, m)
    lines += [
        "vehicle:                          # the car itself: every consumer (physics baseline, MPCs, track) reads it here",
        f"  mass: {_fmt(vehicle['mass']) if 'mass' in vehicle else 'null'}" + ("" if "mass" in vehicle else "                      # fill in [kg]"),
        f"  lf: {_fmt(vehicle['lf']) if 'lf' in vehicle else 'null'}"
        + ("" if "lf" in vehicle else "                        # fill in [m] CG -> front axle"),
        f"  lr: {_fmt(vehicle['lr']) if 'lr' in vehicle else 'null'}"
        + ("" if "lr" in vehicle else "                        # fill in [m] CG -> rear axle"),
    ]
    if not road:
        lines.append(
            f"  steering_ratio: {_fmt(vehicle['steering_ratio']) if 'steering_ratio' in vehicle else 'null'}          # fill in (steering wheel / road wheel)"
        )
    if "steer_range" in vehicle:
        lines.append(f"  steer_range: [{-abs(vehicle['steer_range']):.4f}, {abs(vehicle['steer_range']):.4f}]")
    elif srange is not None:
        lines.append(f"  steer_range: [{srange[0]:.4f}, {srange[1]:.4f}]   # guess: the log's largest |steer| [rad]; the actuator may reach further")
    else:
        lines.append("  steer_range: null                # fill in [rad] of the steer channel")
    lines.append("  longitudinal_range: [-1.0, 1.0]" + ("" if lon == "pedal" else "   # fill in [m/s^2] of the accel channel"))
    lines.append("gap: 0.1                           # [s] a silence longer than this splits a segment")
    lines.append("reference: first_fix")
    if d.from_csv:
        tc = d.time_column or "null"
        lines.append(
            f"csv: {{time: {{column: {tc}, scale: 1.0}}}}" + ("   # guess: the time column [s]" if d.time_column else "   # fill in the time column")
        )
    lines.append("channels:")
    for ch in STATE + ("steer",):
        src = d.chosen.get(ch)
        if src is None:
            lines.append(f"  {ch}: {{{key}: [null]}}            # fill in: no {key[:-1]} looked like {ch}")
            continue
        spec = [f"{key}: [{src.name}]"]
        if ch == "yaw":
            spec.insert(0, "transform: unwrap_deg" if src.unit == "deg" else "transform: unwrap_rad")
        elif ch != "yaw" and SCALE.get(src.unit or "", 1.0) != 1.0:
            spec.append(f"scale: {SCALE[src.unit or '']!r}")
        unit = f" [{src.unit}]" if src.unit else ""
        lines.append(f"  {ch}: {{{', '.join(spec)}}}   # {d.notes[ch]}{unit}")
    if lon == "pedal":
        th, br = d.chosen.get("throttle"), d.chosen.get("brake")
        if th is not None and br is not None:
            th_full = 100.0 if th.unit == "%" else (th.high or 1.0)
            br_full = br.high if br.high else 1.0
            lines.append(
                f"  pedal: {{transform: pedal_from_throttle_brake, {key}: [{th.name}, {br.name}], params: {{throttle_full: {th_full!r}, brake_full: {br_full!r}}}}}"
                f"   # guess: throttle_full from the unit ({th.unit or '?'}), brake_full = the largest brake seen ({br.unit or '?'}): set the full-brake value"
            )
        else:
            lines.append(f"  pedal: {{{key}: [null]}}            # fill in: a signed pedal, or throttle + brake with pedal_from_throttle_brake")
    else:
        a = d.chosen["accel"]
        lines.append(f"  accel: {{{key}: [{a.name}]}}   # {d.notes['accel']}")
    if not d.from_csv:
        lines.append("# Messages and signals of the DBC (unit, range):")
        for s in d.sources:
            lines.append(f"#   {s.name} [{s.unit or '-'}] {s.low} .. {s.high}")
    return "\n".join(lines) + "\n"


@dataclass
class SourceCheck:
    """One source of a checked drive: the channels it feeds, its clock, what was dropped from it."""

    name: str
    kind: str  # can | table
    files: list[str]
    coverage: dict[str, float]  # channel -> valid fraction of the drive's grid points (the channels this source feeds)
    dropped: dict[str, int]  # frames (CAN) or rows (table) removed, by reason (a bad or out-of-order time among them)
    offset_s: float | None = None  # table: added to its time to put it on the reference clock
    method: str | None = None  # reference (the CAN clock) | given | estimated
    reference: str | None = None  # estimated: what it was correlated with
    correlation: float | None = None  # estimated: the Pearson correlation at the offset
    covers: float | None = None  # table: fraction of the reference's span its samples overlap
    rows: int | None = None  # table: data rows in the file
    rows_kept: int | None = None


@dataclass
class CheckResult:
    """One drive (a log file, or a drive folder of several sources) ingested with the profile."""

    drive: str
    log: str  # the file, or the drive's folder
    rows: int
    segments: int
    span_points: int  # 20 ms grid points from the first row to the last (rows / span_points: the time covered)
    coverage: dict[str, float]  # channel -> valid fraction of the grid points inside the intervals with data
    sources: list[SourceCheck]
    yaw_jumps: list[tuple[float, float]]  # (time [s] from the drive's start, jump [rad])
    report: dict  # the drive's ingest report (pipeline.ingest.stage.LogReport)

    @property
    def time_covered(self) -> float:
        return self.rows / self.span_points if self.span_points else 0.0


def check(profile_path: str | Path, log: str | Path, dbc: str | Path | None = None) -> list[CheckResult]:
    """Ingest everything `ddk ingest` takes at `log` (a log file, a folder of logs, a drive folder of several
    sources, a folder of drives) with the profile into a scratch folder, as ingest would: per drive, coverage
    per channel and per source, each table source's clock offset, the rows dropped, and the yaw jumps."""
    import tempfile

    import pandas as pd

    from ddk.channels import DT
    from pipeline.artifacts.ingested import read_log_file
    from pipeline.ingest.sources import profile_of
    from pipeline.ingest.stage import find_inputs, ingest_drive

    profile = profile_of(profile_path)
    drives = find_inputs([log], profile)
    out: list[CheckResult] = []
    with tempfile.TemporaryDirectory(prefix="ddk-profile-check-") as tmp:
        for drive in drives:
            rep = ingest_drive(drive, dbc, profile_path, tmp)
            df = read_log_file(rep.output) if rep.output else pd.DataFrame()
            jumps: list[tuple[float, float]] = []
            span = 0
            if len(df):
                t0 = float(df["t"].iloc[0])
                span = int(round((float(df["t"].iloc[-1]) - t0) / DT)) + 1
                for _, g in df.groupby("segment", sort=True):
                    dy = np.diff(g["yaw"].to_numpy())
                    for i in np.flatnonzero(np.abs(dy) > YAW_JUMP):
                        jumps.append((float(g["t"].iloc[i + 1]) - t0, float(dy[i])))
            d = rep.to_dict()
            out.append(CheckResult(drive.name, rep.log, len(df), rep.segments, span, dict(rep.coverage), _sources(profile, d), jumps, d))
    return out


def _sources(profile: Any, rep: dict) -> list[SourceCheck]:
    """The report's sources with the channels each feeds (a one-source log: that source, its rows' rejects)."""
    can_name = next((n for n, sp in profile.sources.items() if sp.kind == "can"), "can")
    fed: dict[str, list[str]] = {}
    for name, spec in profile.channels.items():
        fed.setdefault(spec.source if spec.from_table else can_name, []).append(name)
    cov = rep["coverage"]

    def nonzero(counts: dict | None) -> dict[str, int]:
        return {k: int(v) for k, v in (counts or {}).items() if v}

    out = []
    for name in sorted(fed, key=lambda n: list(profile.sources).index(n) if n in profile.sources else len(profile.sources)):
        info = rep["sources"].get(name)
        chans = {c: float(cov.get(c, 0.0)) for c in fed[name]}
        files = rep["files"].get(name) or [rep["log"]]
        if info is None or info.get("kind") == "can":  # the reference clock, or the only source of a one-file log
            kind = "can" if name == can_name and profile.uses_can else "table"
            out.append(SourceCheck(name, kind, files, chans, nonzero(rep["rejected"]), method="reference" if info else None))
            continue
        ref, ov = info.get("span") or (0.0, 0.0), info.get("overlap") or (0.0, 0.0)
        can_span = rep["sources"].get(can_name, {}).get("span") or ref
        width = float(can_span[1]) - float(can_span[0])
        out.append(
            SourceCheck(
                name,
                "table",
                files,
                chans,
                nonzero(info.get("rejected")),
                offset_s=float(info["offset_s"]),
                method=str(info["method"]),
                reference=info.get("reference"),
                correlation=info.get("correlation"),
                covers=(float(ov[1]) - float(ov[0])) / width if width > 0 else None,
                rows=info.get("rows"),
                rows_kept=info.get("rows_kept"),
            )
        )
    return out
