"""Vehicle profiles: which DBC signals or CSV columns feed each pipeline channel.

Schema: docs/contracts.md ("Vehicle profile"). `load_profile` checks the file
on its own; `check_against_dbc` checks every named message/signal exists. Both
raise `ProfileError` with a one-line message naming the profile and the problem.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pipeline.channels import LONGITUDINAL, STATE, controls_for
from pipeline.errors import ProfileError
from pipeline.transforms import TRANSFORMS

_TOP_KEYS = {"name", "longitudinal", "steer_is", "steering_ratio", "gap", "reference", "channels", "csv", "checksum"}
_CHANNEL_KEYS = {"transform", "signals", "columns", "scale", "offset", "kind", "max_age", "params"}
KINDS = ("continuous", "discrete")


@dataclass(frozen=True)
class ChannelSpec:
    """How one pipeline channel is made from its sources."""

    name: str
    sources: tuple[str, ...]  # "Message.Signal" (CAN) or column names (CSV)
    from_csv: bool
    transform: str = "linear"
    scale: float = 1.0
    offset: float = 0.0
    kind: str = "continuous"  # continuous: linear interpolation; discrete: sample-and-hold
    max_age: float = 0.1  # [s]
    params: Mapping[str, float] = field(default_factory=dict)

    def messages(self) -> tuple[str, ...]:
        """The DBC messages this channel reads (CAN only), in first-use order."""
        return tuple(dict.fromkeys(s.split(".", 1)[0] for s in self.sources)) if not self.from_csv else ()


@dataclass(frozen=True)
class VehicleProfile:
    name: str
    longitudinal: str
    steer_is: str
    steering_ratio: float
    gap: float  # [s] a required message silent for longer splits a segment
    reference: tuple[float, float] | None  # (lat0, lon0) or None for the first fix
    channels: Mapping[str, ChannelSpec]
    csv_time_column: str | None = None
    csv_time_scale: float = 1.0
    path: str = ""

    @property
    def output_channels(self) -> tuple[str, ...]:
        return STATE + controls_for(self.longitudinal)

    def can_signals(self) -> dict[str, tuple[str, ...]]:
        """message -> signals the profile needs from it."""
        out: dict[str, dict[str, None]] = {}
        for ch in self.channels.values():
            if ch.from_csv:
                continue
            for s in ch.sources:
                m, sig = s.split(".", 1)
                out.setdefault(m, {})[sig] = None
        return {m: tuple(s) for m, s in out.items()}


def _num(path: Path, where: str, value: Any, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ProfileError(path, f"{where} must be a finite number, not {value!r}")
    if positive and value <= 0:
        raise ProfileError(path, f"{where} must be > 0, not {value!r}")
    return float(value)


def load_profile(path: str | Path) -> VehicleProfile:
    """Read and check a vehicle profile YAML file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ProfileError(path, "profile file not found") from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ProfileError(path, f"not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ProfileError(path, "a profile must be a YAML mapping")
    return profile_from_dict(data, path)


def profile_from_dict(data: Mapping[str, Any], path: str | Path = "<profile>") -> VehicleProfile:
    path = Path(path)
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ProfileError(path, f"unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(_TOP_KEYS))})")
    for key in ("name", "longitudinal", "channels"):
        if key not in data:
            raise ProfileError(path, f"missing key {key!r}")
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise ProfileError(path, "name must be a non-empty string")
    longitudinal = data["longitudinal"]
    if longitudinal not in LONGITUDINAL:
        raise ProfileError(path, f"longitudinal must be one of {', '.join(LONGITUDINAL)}, not {longitudinal!r}")
    steer_is = data.get("steer_is", "steering_wheel")
    if steer_is not in ("steering_wheel", "road_wheel"):
        raise ProfileError(path, f"steer_is must be steering_wheel or road_wheel, not {steer_is!r}")
    steering_ratio = _num(path, "steering_ratio", data.get("steering_ratio", 1.0), positive=True)
    gap = _num(path, "gap", data.get("gap", 0.1), positive=True)
    ref = data.get("reference", "first_fix")
    reference: tuple[float, float] | None
    if ref == "first_fix":
        reference = None
    elif isinstance(ref, dict) and set(ref) == {"lat", "lon"}:
        lat, lon = _num(path, "reference.lat", ref["lat"]), _num(path, "reference.lon", ref["lon"])
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ProfileError(path, f"reference ({lat}, {lon}) is not a latitude/longitude in degrees")
        reference = (lat, lon)
    else:
        raise ProfileError(path, f"reference must be first_fix or {{lat: ..., lon: ...}}, not {ref!r}")

    chans = data["channels"]
    if not isinstance(chans, dict):
        raise ProfileError(path, "channels must be a mapping of channel name -> spec")
    wanted = STATE + controls_for(longitudinal)
    missing = [c for c in wanted if c not in chans]
    if missing:
        raise ProfileError(path, f"channel(s) {', '.join(missing)} missing (a profile maps every one of {', '.join(wanted)})")
    extra = sorted(set(chans) - set(wanted))
    if extra:
        raise ProfileError(path, f"unknown channel(s) {', '.join(extra)} (channels: {', '.join(wanted)})")
    channels = {c: _channel(path, c, chans[c]) for c in wanted}

    csv = data.get("csv")
    csv_col, csv_scale = None, 1.0
    if any(ch.from_csv for ch in channels.values()):
        if not isinstance(csv, dict) or not isinstance(csv.get("time"), dict) or "column" not in csv["time"]:
            raise ProfileError(path, "channels use CSV columns, so csv: {time: {column: ..., scale: ...}} is required")
        csv_col = str(csv["time"]["column"])
        csv_scale = _num(path, "csv.time.scale", csv["time"].get("scale", 1.0), positive=True)
        if any(not ch.from_csv for ch in channels.values()):
            raise ProfileError(path, "a profile maps either DBC signals or CSV columns for all channels, not a mix")
    if data.get("checksum") is not None:
        raise ProfileError(path, "checksum verification is not implemented; remove the checksum key")
    return VehicleProfile(name, longitudinal, steer_is, steering_ratio, gap, reference, channels, csv_col, csv_scale, str(path))


def _channel(path: Path, name: str, spec: Any) -> ChannelSpec:
    where = f"channel {name}"
    if not isinstance(spec, dict):
        raise ProfileError(path, f"{where}: spec must be a mapping")
    unknown = sorted(set(spec) - _CHANNEL_KEYS)
    if unknown:
        raise ProfileError(path, f"{where}: unknown key(s) {', '.join(unknown)}")
    if ("signals" in spec) == ("columns" in spec):
        raise ProfileError(path, f"{where}: give exactly one of signals (DBC) or columns (CSV)")
    from_csv = "columns" in spec
    sources = spec["columns"] if from_csv else spec["signals"]
    if not isinstance(sources, list) or not sources or not all(isinstance(s, str) and s for s in sources):
        raise ProfileError(path, f"{where}: {'columns' if from_csv else 'signals'} must be a non-empty list of names")
    if not from_csv:
        bad = [s for s in sources if s.count(".") < 1 or not all(s.split(".", 1))]
        if bad:
            raise ProfileError(path, f"{where}: signal {bad[0]!r} must be written Message.Signal")
    transform = spec.get("transform", "linear")
    if transform not in TRANSFORMS:
        raise ProfileError(path, f"{where}: unknown transform {transform!r} (known: {', '.join(TRANSFORMS)})")
    t = TRANSFORMS[transform]
    if len(sources) != t.arity:
        raise ProfileError(path, f"{where}: transform {transform} takes {t.arity} signal(s), {len(sources)} given")
    if t.needs_samples and not from_csv and len({s.split(".", 1)[0] for s in sources}) > 1:
        raise ProfileError(path, f"{where}: transform {transform} needs all its signals from one message")
    params = spec.get("params", {}) or {}
    if not isinstance(params, dict):
        raise ProfileError(path, f"{where}: params must be a mapping")
    bad_params = sorted(set(params) - set(t.params))
    if bad_params:
        raise ProfileError(path, f"{where}: transform {transform} takes no param(s) {', '.join(bad_params)}")
    params = {k: _num(path, f"{where}: params.{k}", v, positive=True) for k, v in params.items()}
    kind = spec.get("kind", "continuous")
    if kind not in KINDS:
        raise ProfileError(path, f"{where}: kind must be continuous or discrete, not {kind!r}")
    return ChannelSpec(
        name=name,
        sources=tuple(sources),
        from_csv=from_csv,
        transform=transform,
        scale=_num(path, f"{where}: scale", spec.get("scale", 1.0)),
        offset=_num(path, f"{where}: offset", spec.get("offset", 0.0)),
        kind=kind,
        max_age=_num(path, f"{where}: max_age", spec.get("max_age", 0.1), positive=True),
        params=params,
    )


def check_against_dbc(profile: VehicleProfile, db: Any) -> None:
    """Every message and signal the profile names exists in the cantools database `db`."""
    path = Path(profile.path)
    by_name = {m.name: m for m in db.messages}
    for ch in profile.channels.values():
        if ch.from_csv:
            raise ProfileError(path, f"channel {ch.name}: a CSV profile cannot be used with a DBC and CAN logs")
        for src in ch.sources:
            msg_name, sig_name = src.split(".", 1)
            msg = by_name.get(msg_name)
            if msg is None:
                raise ProfileError(path, f"channel {ch.name}: message {msg_name!r} is not in the DBC")
            if sig_name not in {s.name for s in msg.signals}:
                raise ProfileError(path, f"channel {ch.name}: signal {src!r} is not in the DBC")
