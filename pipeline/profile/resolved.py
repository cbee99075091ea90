"""The resolved vehicle profile: a frozen `VehicleProfile` in which every channel knows its source.

What pipeline.profile.load makes of a checked `ProfileFile` (v1 spellings become v2 ones);
ingest, gridding, decoding and streaming read only this.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from pipeline.channels import STATE, controls_for
from pipeline.errors import ProfileError
from pipeline.profile.schema import VehicleParams


@dataclass(frozen=True)
class ChannelSpec:
    """How one pipeline channel is made from one source's inputs."""

    name: str
    inputs: tuple[str, ...]  # "Message.Signal" (CAN source) or column names (table source)
    from_table: bool
    source: str = "can"
    transform: str = "linear"
    scale: float = 1.0
    offset: float = 0.0
    kind: str = "continuous"  # continuous: linear interpolation; discrete: sample-and-hold
    max_age: float = 0.1  # [s]
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def sources(self) -> tuple[str, ...]:  # v1 name of `inputs`
        return self.inputs

    @property
    def from_csv(self) -> bool:  # v1 name of `from_table`
        return self.from_table

    def pairs(self) -> tuple[tuple[str, str], ...]:
        """(group, name) of each input: (message, signal) for CAN, (source, column) for a table source."""
        if self.from_table:
            return tuple((self.source, c) for c in self.inputs)
        return tuple((group, name) for group, name in (s.split(".", 1) for s in self.inputs))  # 'message.signal' (the loader checks)

    def groups(self) -> tuple[str, ...]:
        """The sample groups (DBC messages, or the table source) this channel reads, in first-use order."""
        return tuple(dict.fromkeys(g for g, _ in self.pairs()))

    def messages(self) -> tuple[str, ...]:
        """The DBC messages this channel reads (CAN only), in first-use order."""
        return () if self.from_table else self.groups()


@dataclass(frozen=True)
class SourceSpec:
    """One source of a drive: CAN logs, or a table (CSV/Parquet) with its own clock."""

    name: str
    kind: str  # can | table
    match: str | None = None
    time_column: str | None = None  # table
    time_scale: float = 1.0
    clock_offset: float | None = 0.0  # [s] added to its time; None: auto (estimated with align)
    align_column: str | None = None
    align_with: str | None = None  # the channel of another source it is aligned with ("align:<source>" for an inline one)
    align_channel: ChannelSpec | None = None  # how that signal is made (the channel's spec, or the inline one)


@dataclass(frozen=True)
class MessageRules:
    bus: str | None = None
    transmitted: bool | None = None
    checksum: str | None = None  # algorithm (pipeline.decode.checksums.CHECKSUMS)
    checksum_signal: str | None = None
    counter_signal: str | None = None
    # signal -> plausibility: (low, high) instead of the DBC's range, False for no check (absent: the DBC's)
    plausible: Mapping[str, tuple[float, float] | bool] = field(default_factory=dict)


# Features of schema v2 a consumer may not implement yet: it must refuse a profile that uses one (`refuse_unsupported`).
FEATURES = (
    "buses",
    "transmitted",
    "checksum",
    "counter",
    "several_sources",
    "clock_offset",
    "time_zone",
    "position_lever_arm",
    "position_lever_arm_auto",
)


@dataclass(frozen=True)
class VehicleProfile:
    name: str
    longitudinal: str
    steer_is: str
    gap: float  # [s] a required message silent for longer splits a segment
    reference: tuple[float, float] | None  # (lat0, lon0) or None for the first fix
    channels: Mapping[str, ChannelSpec]
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    sources: Mapping[str, SourceSpec] = field(default_factory=dict)
    buses: Mapping[str, tuple[int | str, ...]] = field(default_factory=dict)
    default_bus: str | None = None
    transmitted: bool = False
    messages: Mapping[str, MessageRules] = field(default_factory=dict)
    time_zone: str | None = None  # as written; None: UTC
    # [m] (forward, left) of the point x/y are measured at; None: as logged; "auto": fitted per drive by ingest
    position_lever_arm: tuple[float, float] | Literal["auto"] | None = None
    path: str = ""

    # -- the car
    @property
    def steering_ratio(self) -> float:
        """Steering-wheel / road-wheel angle: 1 for steer_is: road_wheel; a steering_wheel profile must give it."""
        if self.vehicle.steering_ratio is not None:
            return self.vehicle.steering_ratio
        if self.steer_is == "road_wheel":
            return 1.0
        raise ProfileError(self.path, "vehicle.steering_ratio missing (steer_is: steering_wheel needs it)")

    def need(self, key: str, consumer: str) -> Any:
        """vehicle.<key>, or a ProfileError saying that `consumer` needs it."""
        v = self.steering_ratio if key == "steering_ratio" else getattr(self.vehicle, key)
        if v is None:
            raise ProfileError(self.path, f"vehicle.{key} missing ({consumer} needs it)")
        return v

    # -- channels
    @property
    def output_channels(self) -> tuple[str, ...]:
        return STATE + controls_for(self.longitudinal)

    def required_groups(self) -> list[str]:
        """Every sample group (DBC message or table source) a channel reads, in first-use order."""
        return list(dict.fromkeys(g for spec in self.channels.values() for g in spec.groups()))

    def can_signals(self) -> dict[str, tuple[str, ...]]:
        """message -> signals the profile needs from it (channels, checksums and counters)."""
        out: dict[str, dict[str, None]] = {}
        for ch in self.channels.values():
            if not ch.from_table:
                for m, sig in ch.pairs():
                    out.setdefault(m, {})[sig] = None
        for src in self.sources.values():
            if src.align_channel is not None and not src.align_channel.from_table:
                for m, sig in src.align_channel.pairs():
                    out.setdefault(m, {})[sig] = None
        for m, rule in self.messages.items():
            for rule_signal in (rule.checksum_signal, rule.counter_signal):
                if rule_signal is not None:
                    out.setdefault(m, {})[rule_signal] = None
        return {m: tuple(s) for m, s in out.items()}

    # -- sources
    def sources_of(self, kind: str) -> list[SourceSpec]:
        return [s for s in self.sources.values() if s.kind == kind]

    @property
    def uses_can(self) -> bool:
        return any(not ch.from_table for ch in self.channels.values())

    @property
    def csv_time_column(self) -> str | None:  # v1: the time column of the one table source
        tables = self.sources_of("table")
        return tables[0].time_column if len(tables) == 1 else None

    @property
    def csv_time_scale(self) -> float:
        tables = self.sources_of("table")
        return tables[0].time_scale if len(tables) == 1 else 1.0

    # -- buses and frame rules
    def bus_of(self, message: str) -> str | None:
        """The bus a message is taken from (None: any bus; seen on two is an error)."""
        rule = self.messages.get(message)
        return rule.bus if rule is not None and rule.bus is not None else self.default_bus

    def transmitted_counts(self, message: str) -> bool:
        rule = self.messages.get(message)
        return rule.transmitted if rule is not None and rule.transmitted is not None else self.transmitted

    @property
    def time_zone_name(self) -> str:
        return self.time_zone or "UTC"

    def features(self) -> set[str]:
        """The v2 features (`FEATURES`) this profile uses."""
        out = set()
        if self.buses or self.default_bus or any(r.bus for r in self.messages.values()):
            out.add("buses")
        if self.transmitted or any(r.transmitted for r in self.messages.values()):
            out.add("transmitted")
        if any(r.checksum for r in self.messages.values()):
            out.add("checksum")
        if any(r.counter_signal for r in self.messages.values()):
            out.add("counter")
        if len(self.sources) > 1:
            out.add("several_sources")
        if any(s.clock_offset != 0.0 for s in self.sources.values()):
            out.add("clock_offset")
        if self.time_zone is not None:
            out.add("time_zone")
        if self.position_lever_arm == "auto":  # a feature of its own: the fit needs the whole drive (no streaming)
            out.add("position_lever_arm_auto")
        elif self.position_lever_arm is not None:
            out.add("position_lever_arm")
        return out

    def refuse_unsupported(self, supported: set[str] | frozenset[str], consumer: str) -> None:
        """A ProfileError if the profile uses a feature `consumer` does not implement (never silently ignored)."""
        missing = sorted(self.features() - set(supported), key=FEATURES.index)
        if missing:
            raise ProfileError(self.path, f"uses {', '.join(missing)}, which {consumer} does not implement yet (docs/contracts.md)")
