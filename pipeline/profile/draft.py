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

# channel -> name patterns (regular expressions on a lower-cased, separator-normalised name with its unit and
# Greek letters spelled out: ψ -> psi, ψ̇ -> psi_dot), best first
PATTERNS: dict[str, tuple[str, ...]] = {
    "time": (r"^(time|timestamp|t)(_s|_sec)?$", r"time", r"^t_"),
    "x": (r"east", r"^(pos_)?x(_m)?$", r"easting", r"pos.*x"),
    "y": (r"north", r"^(pos_)?y(_m)?$", r"northing", r"pos.*y"),
    "yaw": (r"heading", r"^yaw(_rad|_deg|_angle)?$", r"^(psi|phi)$", r"^psi", r"course"),
    "vx": (
        r"(speed|vel|v)_?(long|lon|x|fwd|forward)", r"vel(ocity)?_?(x|long|lon|fwd|forward)", r"^vx", r"^u$",
        r"^speed(_mps|_kph|_kmh)?$", r"vehicle_?speed", r"veh_?spd", r"forward",
    ),
    "vy": (r"(speed|vel|v)_?(lat|y|side)", r"vel(ocity)?_?(y|lat|side)", r"^vy", r"^v$", r"lateral.*(speed|vel)"),
    "yaw_rate": (
        r"yaw_?rate", r"gyro_?z", r"^r(_dps|_rps)?$", r"^(psi|phi)_?dot$", r"^d_?(psi|phi)$", r"^omega(_z)?$", r"ang_?rate_?z",
        r"turn_?rate", r"yaw_?vel",
    ),
    "steer": (r"steer", r"road_?wheel", r"wheel_?angle", r"^delta"),
    "throttle": (r"throttle", r"accel_?pedal", r"gas", r"^tps$", r"^app$"),
    "brake": (r"brake", r"^bp"),
    "accel": (r"^ax$", r"accel_?cmd", r"long_?acc"),
}  # fmt: skip
# A steering signal that is not the steering angle itself, or a second sensor of it: drafted only when no other is there.
NOT_MAIN_STEER = r"request|req$|cmd|command|target|desired|setpoint|rate|speed|velocity|torque|trq|secondary|redundant|backup|aux|sensor_?2|_2$|2$|_b$|raw|checksum|counter|status|valid|qf|fraction|fine"
GREEK = {"ψ": "psi", "φ": "phi", "ϕ": "phi", "ω": "omega", "δ": "delta", "β": "beta", "θ": "theta", "Ψ": "psi", "Φ": "phi", "Ω": "omega"}
_UNIT_AT_END = re.compile(r"^(.*?)\s*[\(\[]\s*([^\)\]]*?)\s*[\)\]]\s*$")


def split_unit(name: str) -> tuple[str, str | None]:
    """'ψ̇ (rad/s)' -> ('ψ̇', 'rad/s'); 'Velocity X [m/s]' -> ('Velocity X', 'm/s'); 'speed_mps' -> ('speed_mps', None)."""
    m = _UNIT_AT_END.match(name.strip())
    return (m.group(1).strip(), m.group(2).strip()) if m and m.group(1).strip() else (name.strip(), None)


def _norm(name: str) -> str:
    name = split_unit(name)[0]
    s = "".join(GREEK.get(c, c) for c in name).replace("\u0307", "_dot")  # ψ̇: psi + a combining dot above
    s = re.sub(r"([a-z])([A-Z])", r"\1_\2", s)
    return re.sub(r"[^a-z0-9]+", "_", s.lower()).strip("_")


def unit_of(name: str, unit: str | None = None) -> str | None:
    """A unit from an explicit unit string or the name's suffix: m, s, rad, deg, m/s, km/h, rad/s, deg/s, %, kPa, bar."""
    u = (unit or split_unit(name)[1] or "").strip().lower().replace(" ", "")
    table = {
        "m": "m", "s": "s", "rad": "rad", "deg": "deg", "°": "deg", "m/s": "m/s", "km/h": "km/h", "kph": "km/h",
        "rad/s": "rad/s", "deg/s": "deg/s", "°/s": "deg/s", "%": "%", "kpa": "kPa", "bar": "bar", "mpa": "MPa", "m/s^2": "m/s^2", "m/s2": "m/s^2",
        "degree": "deg", "degrees": "deg", "rad/sec": "rad/s", "deg/sec": "deg/s", "degree/s": "deg/s", "kmh": "km/h", "km/hr": "km/h",
        "pct": "%", "percent": "%", "mps": "m/s", "sec": "s",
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
    time_scale: float = 1.0  # the time column's unit in seconds (a column in ms: 0.001)
    buses: dict[str, list[int | str]] = field(default_factory=dict)  # --log: bus name -> the channel it was seen on
    default_bus: str | None = None
    bus_note: str = ""
    table: Draft | None = None  # --log: the table export beside the log (a second source of the drive)
    table_match: str | None = None


def _penalty(src: Source, channel: str) -> int:
    """0 for a likely main source of the channel; more for a secondary sensor, a rate, a torque (steer only)."""
    if channel != "steer":
        return 0
    full = _norm(src.name.replace(".", "_"))
    return 2 * bool(re.search(NOT_MAIN_STEER, full)) + (src.unit not in (None, "deg", "rad")) + ("angle" not in full and "sas" not in full)


def _guess(sources: Sequence[Source], channel: str, taken: set[str]) -> Source | None:
    """The source whose name fits the channel best: the main one first (`_penalty`), then the earliest pattern."""
    best: tuple[int, int, int] | None = None
    pick = None
    for k, src in enumerate(sources):
        if src.name in taken:
            continue
        short = _norm(src.name.split(".", 1)[-1])
        hit = next((i for i, pat in enumerate(PATTERNS[channel]) if re.search(pat, short)), None)
        if hit is None:
            continue
        key = (_penalty(src, channel), hit, k)
        if best is None or key < best:
            best, pick = key, src
    return pick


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
        t = d.chosen.pop("time")
        d.time_column = t.name
        d.time_scale = {"ms": 1e-3, "us": 1e-6, "min": 60.0}.get((split_unit(t.name)[1] or "").strip().lower(), 1.0)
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


def draft_from_dbc(path: str | Path, name: str | None = None, log: str | Path | None = None) -> Draft:
    """A draft from a DBC's signals (ranges in its units); with `log`, the buses the log's frames show and a table
    source for a CSV export beside it."""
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
    if log is not None:
        _buses_of(d, db, Path(log))
        _table_beside(d, Path(log))
    return d


def _buses_of(d: Draft, db: Any, log: Path) -> None:
    """The channels the log's frames are on: a bus per channel, the default the one carrying the drafted messages."""
    from pipeline.readers import iter_can_log

    ids = {(m.frame_id, bool(m.is_extended_frame)): m.name for m in db.messages}
    wanted = {c.name.split(".", 1)[0] for c in d.chosen.values()}
    per_channel: dict[Any, int] = {}
    drafted: dict[Any, int] = {}
    for batch in iter_can_log(log):
        chans = [batch.channels[c] for c in batch.channel]
        for ch, fid, ext in zip(chans, batch.arbitration_id.tolist(), batch.is_extended.tolist()):
            per_channel[ch] = per_channel.get(ch, 0) + 1
            if ids.get((fid, bool(ext))) in wanted:
                drafted[ch] = drafted.get(ch, 0) + 1
    seen = [c for c in per_channel if c is not None]
    if len(seen) < 2:
        return
    d.buses = {f"bus{c}" if isinstance(c, int) else str(c): [c] for c in sorted(seen, key=str)}
    main = max(seen, key=lambda c: drafted.get(c, 0))
    d.default_bus = f"bus{main}" if isinstance(main, int) else str(main)
    d.bus_note = f"{log.name} has frames on channels {', '.join(map(str, sorted(seen, key=str)))}; the drafted messages on {main} ({drafted.get(main, 0)} frames)"


def _table_beside(d: Draft, log: Path) -> None:
    """A CSV beside the log is the drive's second source (a GNSS/INS export): its columns drafted as a table source."""
    tables = sorted(p for p in log.parent.iterdir() if p.is_file() and p.suffix.lower() == ".csv" and p != log)
    if not tables:
        return
    t = draft_from_csv(tables[0], tables[0].stem)
    stem = log.name.split(".", 1)[0]
    d.table = t
    d.table_match = "*" + tables[0].name[len(stem) :] if tables[0].name.startswith(stem) else tables[0].name


def latlon(sources: Sequence[Source]) -> tuple[Source, Source] | None:
    """The latitude and longitude [deg] of a GNSS/INS (x and y are then metres east and north of the reference)."""
    lat = next((s for s in sources if re.search(r"(^|_)lat(itude)?(_deg)?$", _norm(s.name.split(".", 1)[-1]))), None)
    lon = next((s for s in sources if re.search(r"(^|_)(lon|lng|long|longitude)(_deg)?$", _norm(s.name.split(".", 1)[-1]))), None)
    return (lat, lon) if lat is not None and lon is not None else None


def _geodetic_line(ch: str, ll: tuple[Source, Source], key: str, source: str | None) -> str:
    where = f"source: {source}, " if source else ""
    transform = "geodetic_east" if ch == "x" else "geodetic_north"
    return f"  {ch}: {{{where}transform: {transform}, {key}: [{_q(ll[0].name)}, {_q(ll[1].name)}]}}   # guess: metres {'east' if ch == 'x' else 'north'} of the latitude/longitude [deg]"


def _channel_line(ch: str, src: Source, key: str, note: str, source: str | None = None) -> str:
    spec = [f"{key}: [{_q(src.name)}]"]
    if source is not None:
        spec.insert(0, f"source: {source}")
    if ch == "yaw" and src.unit == "deg" and re.search(r"heading|course", _norm(src.name)):  # a navigation heading: clockwise from north
        spec.insert(0, "transform: compass_heading_deg")
        note += " (a heading: clockwise from north; a counter-clockwise yaw in deg is unwrap_deg)"
    elif ch == "yaw":
        spec.insert(0, "transform: unwrap_deg" if src.unit == "deg" else "transform: unwrap_rad")
    elif SCALE.get(src.unit or "", 1.0) != 1.0:
        spec.append(f"scale: {SCALE[src.unit or '']!r}")
    unit = f" [{src.unit}]" if src.unit else ""
    return f"  {ch}: {{{', '.join(spec)}}}   # {note}{unit}"


def _q(name: str) -> str:
    """A column or signal name as a YAML flow scalar: plain where it can be, else double-quoted ('vx (m/s)', '# time(s)')."""
    import json

    return name if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.]*", name) else json.dumps(name, ensure_ascii=False)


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
    elif srange is not None and steer is not None:
        where = (
            "the log's largest |steer|"
            if d.from_csv
            else f"the DBC's range of {steer.name}, {steer.low:g} .. {steer.high:g} {steer.unit or '(no unit)'}"
        )
        lines.append(f"  steer_range: [{srange[0]:.4f}, {srange[1]:.4f}]   # guess: {where}, in rad; the actuator may reach less or further")
    else:
        lines.append("  steer_range: null                # fill in [rad] of the steer channel")
    lines.append("  longitudinal_range: [-1.0, 1.0]" + ("" if lon == "pedal" else "   # fill in [m/s^2] of the accel channel"))
    lines.append("gap: 0.1                           # [s] a silence longer than this splits a segment")
    lines.append("reference: first_fix")
    if d.from_csv:
        tc = _q(d.time_column) if d.time_column else "null"
        lines.append(
            f"csv: {{time: {{column: {tc}, scale: {d.time_scale!r}}}}}"
            + ("   # guess: the time column [s]" if d.time_column else "   # fill in the time column")
        )
    if d.buses:
        flow = ", ".join(f"{b}: [{', '.join(_q(str(c)) if isinstance(c, str) else str(c) for c in chans)}]" for b, chans in d.buses.items())
        lines.append(f"buses: {{{flow}}}   # guess: {d.bus_note}")
        lines.append(f"default_bus: {d.default_bus}   # guess: the bus of the drafted messages; a message on another bus: messages.<name>.bus")
    table = d.table
    if table is not None:
        lines += [
            "sources:                           # guess: the drive is the CAN log and the table export beside it (a drive folder each)",
            "  can: {kind: can}",
            "  table:",
            "    kind: table",
            f"    match: {_q(d.table_match or '*.csv')}   # the table's file in each drive folder",
            f"    time: {{column: {_q(table.time_column) if table.time_column else 'null'}, scale: {table.time_scale!r}}}"
            + ("" if table.time_column else "   # fill in the time column"),
        ]
        rate = table.chosen.get("yaw_rate")
        if rate is not None and "yaw_rate" in d.chosen:
            lines.append(
                "    clock_offset: auto               # guess: its own clock, estimated against the CAN yaw rate (report.json says how well)"
            )
            lines.append(
                f"    align: {{column: {_q(rate.name)}, with: yaw_rate}}   # a table yaw rate of the other sign: with: {{signals: [...], scale: -1.0}}"
            )
        else:
            lines.append("    clock_offset: 0.0                # guess: the CAN log's clock; auto with align: {column, with} estimates it")
    lines.append("channels:")
    for ch in STATE + ("steer",):
        src = d.chosen.get(ch)
        own_ll, table_ll = latlon(d.sources), latlon(table.sources) if table is not None else None
        if src is not None:
            lines.append(_channel_line(ch, src, key, d.notes[ch]))
        elif ch in ("x", "y") and own_ll is not None:
            lines.append(_geodetic_line(ch, own_ll, key, None))
        elif ch in ("x", "y") and table_ll is not None and not (table is not None and ch in table.chosen):
            lines.append(_geodetic_line(ch, table_ll, "columns", "table"))
        elif table is not None and ch in table.chosen:
            lines.append(_channel_line(ch, table.chosen[ch], "columns", table.notes[ch] + " (the table)", source="table"))
        else:
            lines.append(f"  {ch}: {{{key}: [null]}}            # fill in: no {key[:-1]} looked like {ch}")
    if lon == "pedal":
        th, br = d.chosen.get("throttle"), d.chosen.get("brake")
        if th is not None and br is not None:
            th_full = 100.0 if th.unit == "%" else (th.high or 1.0)
            br_full = 100.0 if br.unit == "%" else (br.high if br.high else 1.0)
            seen = "the DBC's largest" if not d.from_csv else "the largest seen"
            th_why = "100 % (the unit)" if th.unit == "%" else f"{seen} ({th.unit or 'no unit'})"
            br_why = "100 % (the unit)" if br.unit == "%" else f"{seen} ({br.unit or 'no unit'}): set the full-brake value"
            lines.append(
                f"  pedal: {{transform: pedal_from_throttle_brake, {key}: [{_q(th.name)}, {_q(br.name)}], params: {{throttle_full: {th_full!r}, brake_full: {br_full!r}}}}}"
                f"   # guess: throttle_full {th_why}, brake_full {br_why}"
            )
        else:
            lines.append(f"  pedal: {{{key}: [null]}}            # fill in: a signed pedal, or throttle + brake with pedal_from_throttle_brake")
    else:
        a = d.chosen["accel"]
        lines.append(f"  accel: {{{key}: [{_q(a.name)}]}}   # {d.notes['accel']}")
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
