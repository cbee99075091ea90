"""A vehicle profile file as written (schema v2): the pydantic models, with types and ranges, and its JSON Schema.

`ProfileFile` is the YAML exactly as written; pipeline.profile.load checks what spans keys
and resolves it into a `VehicleProfile` (pipeline.profile.resolved). docs/profile.schema.json
is `profile_json_schema()` written out.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from pydantic import BaseModel, ConfigDict, Field, Strict, StrictBool, field_validator, model_validator

from pipeline.channels import LONGITUDINAL
from pipeline.decode.checksums import CHECKSUMS

SCHEMA_VERSION = 2
KINDS = ("continuous", "discrete")

Positive = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
Finite = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Name = Annotated[str, Strict(), Field(min_length=1)]
BusChannel = Annotated[int, Strict(), Field(ge=0)] | Name  # a channel as python-can reports it: 0, 1, ... or "can0"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class VehicleParams(_Model):
    """The car itself. Every key is optional; a consumer that needs a missing one says so (`VehicleProfile.need`)."""

    mass: Positive | None = Field(None, description="[kg] vehicle mass")
    lf: Positive | None = Field(None, description="[m] centre of gravity -> front axle")
    lr: Positive | None = Field(None, description="[m] centre of gravity -> rear axle")
    steering_ratio: Positive | None = Field(None, description="steering-wheel angle / road-wheel angle (1 or absent with steer_is: road_wheel)")
    steer_range: tuple[Finite, Finite] | None = Field(None, description="[rad] range of the steer channel, in its own units")
    longitudinal_range: tuple[Finite, Finite] | None = Field(None, description="range of the pedal [-] or accel [m/s^2] channel")
    iz: Positive | None = Field(None, description="[kg m^2] yaw moment of inertia")
    h_cg: Positive | None = Field(None, description="[m] height of the centre of gravity")
    track: Positive | None = Field(None, description="[m] track width")

    @field_validator("steer_range", "longitudinal_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
        if v is not None and not v[0] < v[1]:
            raise ValueError(f"must be [low, high] with low < high, not {list(v)}")
        return v

    @property
    def wheelbase(self) -> float | None:
        return None if self.lf is None or self.lr is None else self.lf + self.lr


class LeverArm(_Model):
    """Where the position (x, y) is measured: a point on the car, in the body frame from its reference point."""

    forward: Finite = Field(description="[m] ahead of the reference point")
    left: Finite = Field(description="[m] left of the reference point")


class LatLon(_Model):
    lat: Annotated[Finite, Field(ge=-90, le=90)]
    lon: Annotated[Finite, Field(ge=-180, le=180)]


class TimeColumn(_Model):
    column: Name = Field(description="the table's time column")
    scale: Positive = Field(1.0, description="seconds per unit of the time column (0.001 for milliseconds)")


class AlignChannel(_Model):
    """A signal of another source made like a channel, only to estimate a clock offset (e.g. the mean wheel speed)."""

    source: Name | None = None
    signals: list[Name] | None = Field(None, min_length=1)
    columns: list[Name] | None = Field(None, min_length=1)
    transform: Name = "linear"
    scale: Finite = 1.0
    offset: Finite = 0.0
    params: dict[Name, Any] = Field(default_factory=dict)


class Align(_Model):
    column: Name = Field(description="a column of this source that another source also carries (e.g. speed)")
    with_: Name | AlignChannel = Field(
        alias="with", description="the channel (of another source) it is cross-correlated with, or such a signal spelled like a channel"
    )


ClockOffset = Finite | Literal["auto"]


class CanSource(_Model):
    kind: Literal["can"]
    match: Name | None = Field(None, description="glob of this source's files in a drive folder (default: every CAN log)")
    clock_offset: ClockOffset = Field(0.0, description="[s] added to this source's time, or auto (estimated with align)")
    align: Align | None = None


class TableSource(_Model):
    kind: Literal["table"]
    match: Name | None = Field(None, description="glob of this source's file in a drive folder (CSV or Parquet)")
    time: TimeColumn
    clock_offset: ClockOffset = Field(0.0, description="[s] added to this source's time, or auto (estimated with align)")
    align: Align | None = None


class ChecksumRule(_Model):
    algorithm: Literal[tuple(CHECKSUMS)]  # type: ignore[valid-type]
    signal: Name = Field(description="the message's checksum signal (8 bits, byte aligned)")


class CounterRule(_Model):
    signal: Name = Field(description="the message's rolling counter signal (wraps at 2**bits)")


class SignalRule(_Model):
    """Plausibility of one decoded signal: by default its DBC [minimum|maximum] and the values its value table names not available."""

    range: tuple[Finite, Finite] | None = Field(None, description="[low, high] accepted instead of the DBC's range (physical units)")
    check: StrictBool = Field(True, description="false: no range and no not-available check for this signal")

    @model_validator(mode="after")
    def _consistent(self) -> SignalRule:
        if self.range is not None and not self.range[0] <= self.range[1]:
            raise ValueError(f"range must be [low, high] with low <= high, not {list(self.range)}")
        if self.range is not None and not self.check:
            raise ValueError("range: and check: false contradict each other (check: false checks no range)")
        return self


class MessageRule(_Model):
    bus: Name | None = Field(None, description="the bus (a name under buses:) this message is taken from")
    transmitted: StrictBool | None = Field(None, description="frames of this message sent by the logger's own node count too")
    checksum: ChecksumRule | None = None
    counter: CounterRule | None = None
    signals: dict[Name, SignalRule] = Field(default_factory=dict, description="plausibility rules per signal (range, check)")


class ChannelFile(_Model):
    source: Name | None = Field(None, description="the source (under sources:) of this channel's inputs")
    signals: list[Name] | None = Field(None, min_length=1, description="DBC signals written Message.Signal (CAN sources)")
    columns: list[Name] | None = Field(None, min_length=1, description="table columns (table sources)")
    transform: Name = "linear"
    scale: Finite = 1.0
    offset: Finite = 0.0
    kind: Literal[KINDS] = "continuous"  # type: ignore[valid-type]
    max_age: Positive = Field(0.1, description="[s] a grid point whose sample is older is invalid for this channel")
    params: dict[Name, Any] = Field(default_factory=dict)


class CsvSection(_Model):
    time: TimeColumn


class ProfileFile(_Model):
    """A vehicle profile file, schema v2 (docs/contracts.md)."""

    name: Name
    longitudinal: Literal[LONGITUDINAL]  # type: ignore[valid-type]
    steer_is: Literal["steering_wheel", "road_wheel"] = "steering_wheel"
    steering_ratio: Positive | None = Field(None, description="v1 spelling of vehicle.steering_ratio")
    vehicle: VehicleParams | None = None
    gap: Positive = Field(0.1, description="[s] a required message silent for longer splits a segment")
    reference: Literal["first_fix"] | LatLon = "first_fix"
    position_lever_arm: LeverArm | Literal["auto"] | None = Field(
        None,
        description="where x/y are measured (a GNSS antenna, an INS); ingest moves them to the reference point. "
        "auto: ingest fits each drive's arm from its own data (pipeline.grid.lever_arm). Default: as logged",
    )
    time_zone: Name | None = Field(None, description="IANA zone of ASC header dates (default UTC, never the machine's)")
    buses: dict[Name, BusChannel | list[BusChannel]] | None = Field(None, description="bus name -> channel(s) as python-can reports them")
    default_bus: Name | None = None
    transmitted: StrictBool = Field(False, description="frames the logger's own node sent (direction tx) count; default: rejected")
    messages: dict[Name, MessageRule] = Field(default_factory=dict)
    sources: dict[Name, Annotated[CanSource | TableSource, Field(discriminator="kind")]] | None = None
    channels: dict[Name, ChannelFile]
    csv: CsvSection | None = Field(None, description="v1 spelling of one table source")
    checksum: Any = Field(None, description="not a key: checksums are named per message (messages.<name>.checksum)")

    @field_validator("time_zone")
    @classmethod
    def _zone(cls, v: str | None) -> str | None:
        if v is not None:
            try:
                ZoneInfo(v)
            except (ZoneInfoNotFoundError, ValueError):
                raise ValueError(f"{v!r} is not an IANA time zone (e.g. UTC, Europe/Berlin)") from None
        return v

    @model_validator(mode="after")
    def _no_checksum_key(self) -> ProfileFile:
        if self.checksum is not None:
            raise ValueError("checksum: is not a top-level key; name a checksum per message under messages.<name>.checksum")
        return self


def profile_json_schema() -> dict:
    """JSON Schema of a profile file, for editors (docs/profile.schema.json is this, written out)."""
    schema = ProfileFile.model_json_schema(by_alias=True)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "ddk vehicle profile (schema v2)"
    return schema


def write_json_schema(path: str | Path) -> None:
    Path(path).write_text(json.dumps(profile_json_schema(), indent=2, sort_keys=True) + "\n")
