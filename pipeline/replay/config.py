"""The one config of the replay stage: params.yaml `replay:` (the bus, the timing and the streaming evaluation)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ddk.config import Bool, Int, NonNegativeInt, Number, PositiveFloat, PositiveInt, Str, config
from pipeline.errors import ConfigError

CLOCKS = ("log", "bus")


@config(section="replay")
class ReplayConfig:
    """The `replay:` section of params.yaml: bus, timing and streaming-evaluation settings."""

    interface: Str = "virtual"  # any python-can interface
    channel: Str | Int | None = None  # None: a fresh private channel on the virtual interface
    speed: Annotated[float, Number(ge=0)] = 0  # multiple of real time; 0 = as fast as possible (kept as given: the summary records it)
    clock: Literal["log", "bus"] = "log"  # log: the recorded stamps | bus: receive times (pipeline.replay.bus)
    queue_size: NonNegativeInt = 65536  # receiver queue on the virtual bus (the sender blocks while full)
    horizons: Annotated[tuple[PositiveInt, ...], Field(min_length=1)] = (100, 200, 500)  # steps, as evaluate.horizons
    window_stride: PositiveInt = 250  # windows without --episodes: every stride rows of each run ...
    first_row: NonNegativeInt = 4  # ... from this row on (episodes.history_rows), origin = the window's first pose
    chunk_frames: PositiveInt = 512  # decode at the latest after this many frames, even within one 20 ms step
    backjump_s: PositiveFloat = 1.0  # as ingest.backjump_s: a jump back this large starts a segment (and a chunk)
    drain_timeout_s: PositiveFloat = 2.0  # after the last send, wait this long without progress for stragglers
    subsystem: Bool = True  # as evaluate.subsystem: also score a model's interpretable subsystem (<name>-subsystem)
    skip_s: PositiveFloat = 60.0  # MessageSync: idle stretches of the log longer than this are cut short
    send_timeout_s: PositiveFloat = 1.0  # per frame; a send that fails after retries is counted, not fatal
    send_retries: NonNegativeInt = 20

    def __post_init__(self) -> None:
        if len(set(self.horizons)) != len(self.horizons):
            raise ConfigError(f"replay.horizons: distinct step counts needed, got {list(self.horizons)}")
        object.__setattr__(self, "horizons", tuple(sorted(self.horizons)))
        if self.clock == "bus" and self.speed != 1:
            raise ConfigError(f"replay.clock: 'bus' uses receive times, so it needs replay.speed 1 (real time), got {self.speed}")


__all__ = ["CLOCKS", "ReplayConfig"]
