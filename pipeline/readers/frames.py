"""A batch of CAN frames as flat arrays: what screening and decoding work on.

Readers produce `FrameBatch`es (the python-can path through `from_messages`, the
fast readers straight from the file's bytes); a streaming listener builds one
per received chunk the same way, so screening and decoding are the same pure
functions offline and online. `to_messages` is the exact inverse of
`from_messages`: every attribute of a python-can `Message` that a log carries
survives the round trip.

Per frame, besides time, ID and payload:

- `channel`: the bus, as a code into `channels`, the table of the channel values
  as the log names them (see `pipeline.readers.can_log` for each format: an int
  for BLF/ASC/TRC, the interface name for candump, None where the log has none).
  `on_channel(value)` is the mask of one bus.
- `is_rx`: direction (False: a frame the logging node transmitted, candump `T`,
  ASC `Tx`, the BLF direction flag, TRC `Tx`).
- `is_extended`, `is_remote`, `is_error`, `is_fd`, `bitrate_switch`,
  `error_state_indicator`, and `dlc` (python-can's `Message.dlc`: for CAN FD the
  payload length the DLC code stands for, for a remote frame the requested length).
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, fields

import numpy as np

CHANNEL_DTYPE = np.int16  # codes into FrameBatch.channels (at most 32767 distinct buses in one batch)


def _flags(n: int) -> np.ndarray:
    return np.zeros(n, bool)


_UNSET = np.zeros(0, bool)  # an omitted column: FrameBatch.__post_init__ makes its default for N frames


def _unset() -> np.ndarray:
    return _UNSET


@dataclass(frozen=True, eq=False)
class FrameBatch:
    """N frames in file (arrival) order.

    data is (N, W) uint8, zero-padded to W >= 8 bytes; `length` holds each frame's
    real payload length in bytes (python-can's `len(msg.data)`, or `dlc` for remote frames).
    Columns after `is_remote` may be omitted when constructing (defaults: one unnamed
    channel, received, classic CAN, dlc = length).
    """

    timestamp: np.ndarray  # (N,) float64 [s], as the reader reports it (see ReadStats.time_base)
    arbitration_id: np.ndarray  # (N,) uint32, without the extended flag bit
    length: np.ndarray  # (N,) int32, payload bytes
    data: np.ndarray  # (N, W) uint8
    is_extended: np.ndarray  # (N,) bool
    is_error: np.ndarray  # (N,) bool
    is_remote: np.ndarray  # (N,) bool
    channel: np.ndarray = field(default_factory=_unset)  # (N,) int16 code into `channels`
    is_rx: np.ndarray = field(default_factory=_unset)  # (N,) bool, False = transmitted (tx)
    is_fd: np.ndarray = field(default_factory=_unset)  # (N,) bool
    bitrate_switch: np.ndarray = field(default_factory=_unset)  # (N,) bool (CAN FD BRS)
    error_state_indicator: np.ndarray = field(default_factory=_unset)  # (N,) bool (CAN FD ESI)
    dlc: np.ndarray = field(default_factory=_unset)  # (N,) int32, python-can's Message.dlc
    channels: tuple = (None,)  # channel value of each code: int, str or None (no channel in the log)

    def __post_init__(self) -> None:
        n = int(self.timestamp.shape[0])
        defaults = {
            "channel": lambda: np.zeros(n, CHANNEL_DTYPE),
            "is_rx": lambda: np.ones(n, bool),
            "is_fd": lambda: _flags(n),
            "bitrate_switch": lambda: _flags(n),
            "error_state_indicator": lambda: _flags(n),
            "dlc": lambda: np.asarray(self.length, np.int32).copy(),
        }
        for name, make in defaults.items():
            value = getattr(self, name)
            if value is None or value is _UNSET:  # None: omitted too (as before the defaults were typed)
                object.__setattr__(self, name, make())
        if not isinstance(self.channels, tuple):
            object.__setattr__(self, "channels", tuple(self.channels))

    def __len__(self) -> int:
        return int(self.timestamp.shape[0])

    @property
    def is_tx(self) -> np.ndarray:
        """Frames the logging node transmitted (candump `T`, ASC/TRC `Tx`, BLF direction flag)."""
        return ~self.is_rx

    def columns(self) -> dict[str, np.ndarray]:
        """The per-frame arrays by name (everything but the `channels` table)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "channels"}

    def take(self, index: np.ndarray | slice) -> FrameBatch:
        """The frames at `index` (an integer or boolean index, or a slice); the channel table is kept."""
        if not isinstance(index, slice):  # an index array: np.take, a tenth of the time of fancy indexing on the payloads
            index = np.asarray(index)
            if index.dtype == bool and index.shape != (len(self),):  # as a boolean index would: not silently the first rows
                raise IndexError(f"boolean index of shape {index.shape} for {len(self)} frames")
            rows = np.flatnonzero(index) if index.dtype == bool else index
            return FrameBatch(**{k: np.take(v, rows, axis=0) for k, v in self.columns().items()}, channels=self.channels)
        return FrameBatch(**{k: v[index] for k, v in self.columns().items()}, channels=self.channels)

    def channel_values(self) -> np.ndarray:
        """(N,) object array: each frame's channel value (int, str or None)."""
        table = np.empty(len(self.channels), object)
        table[:] = list(self.channels)
        return table[self.channel] if len(self) else np.zeros(0, object)

    def channel_code(self, value: Hashable) -> int | None:
        """The code of channel `value` in this batch's table (exact match: 0 is not "can0"), or None."""
        for code, v in enumerate(self.channels):
            if v == value and type(v) is type(value):
                return code
        return None

    def on_channel(self, value: Hashable) -> np.ndarray:
        """(N,) bool: the frames on channel `value` (int, candump interface name, or None)."""
        code = self.channel_code(value)
        return self.channel == code if code is not None else np.zeros(len(self), bool)

    def chunks(self, n: int) -> Iterator[FrameBatch]:
        """Consecutive batches of at most n frames (none for an empty batch)."""
        for a in range(0, len(self), n):
            yield self.take(slice(a, a + n))

    def equals(self, other: FrameBatch) -> bool:
        """Same frames: every column equal, channels compared by value, payload compared over its real length."""
        return not frame_differences(self, other, limit=1)


def empty_batch(width: int = 8) -> FrameBatch:
    return FrameBatch(
        np.zeros(0, np.float64),
        np.zeros(0, np.uint32),
        np.zeros(0, np.int32),
        np.zeros((0, width), np.uint8),
        _flags(0),
        _flags(0),
        _flags(0),
    )


def intern_channels(values: Sequence[Hashable]) -> tuple[np.ndarray, tuple]:
    """Codes and table of a sequence of channel values (first appearance order; 0 and "0" stay apart)."""
    table: dict[tuple[type, Hashable], int] = {}
    codes = np.empty(len(values), CHANNEL_DTYPE)
    last_key: tuple[type, Hashable] | None = None
    last_code = 0
    for i, v in enumerate(values):
        key = (type(v), v)
        if key != last_key:
            last_code = table.setdefault(key, len(table))
            last_key = key
        codes[i] = last_code
    return codes, tuple(v for _, v in table) if table else (None,)


def from_messages(messages: Iterable) -> FrameBatch:
    """Collect python-can `Message` objects (any iterable, e.g. a LogReader) into a batch.

    One pass with plain list appends: the per-message cost here is what bounds
    the python-can path, so it touches each attribute exactly once.
    """
    ts: list[float] = []
    ids: list[int] = []
    lens: list[int] = []
    dlcs: list[int] = []
    payloads: list[bytes] = []
    ext: list[bool] = []
    err: list[bool] = []
    rtr: list[bool] = []
    chans: list = []
    rx: list[bool] = []
    fd: list[bool] = []
    brs: list[bool] = []
    esi: list[bool] = []
    for m in messages:
        ts.append(m.timestamp)
        ids.append(m.arbitration_id)
        d = bytes(m.data) if m.data is not None else b""
        payloads.append(d)
        rem = m.is_remote_frame
        lens.append(m.dlc if rem else len(d))
        dlcs.append(m.dlc)
        ext.append(m.is_extended_id)
        err.append(m.is_error_frame)
        rtr.append(rem)
        chans.append(m.channel)
        rx.append(m.is_rx)
        fd.append(m.is_fd)
        brs.append(m.bitrate_switch)
        esi.append(m.error_state_indicator)
    n = len(ts)
    if n == 0:
        return empty_batch()
    width = max(8, max(len(p) for p in payloads))
    if all(len(p) == width for p in payloads):
        data = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(n, width).copy()
    else:
        data = np.frombuffer(b"".join(p.ljust(width, b"\0") for p in payloads), dtype=np.uint8).reshape(n, width).copy()
    codes, table = intern_channels(chans)
    return FrameBatch(
        np.asarray(ts, dtype=np.float64),
        np.asarray(ids, dtype=np.uint32),
        np.asarray(lens, dtype=np.int32),
        data,
        np.asarray(ext, dtype=bool),
        np.asarray(err, dtype=bool),
        np.asarray(rtr, dtype=bool),
        channel=codes,
        is_rx=np.asarray(rx, dtype=bool),
        is_fd=np.asarray(fd, dtype=bool),
        bitrate_switch=np.asarray(brs, dtype=bool),
        error_state_indicator=np.asarray(esi, dtype=bool),
        dlc=np.asarray(dlcs, dtype=np.int32),
        channels=table,
    )


def to_messages(batch: FrameBatch) -> Iterator:
    """python-can `Message`s of a batch, in its order: the inverse of `from_messages`."""
    import can

    chans = batch.channel_values()
    cols = batch.columns()
    ts, ids, lens, dlc, data = cols["timestamp"], cols["arbitration_id"], cols["length"], cols["dlc"], cols["data"]
    for i in range(len(batch)):
        remote = bool(batch.is_remote[i])
        yield can.Message(
            timestamp=float(ts[i]),
            arbitration_id=int(ids[i]),
            is_extended_id=bool(batch.is_extended[i]),
            is_error_frame=bool(batch.is_error[i]),
            is_remote_frame=remote,
            channel=chans[i],
            dlc=int(dlc[i]),
            data=b"" if remote else data[i, : int(lens[i])].tobytes(),
            is_fd=bool(batch.is_fd[i]),
            is_rx=bool(batch.is_rx[i]),
            bitrate_switch=bool(batch.bitrate_switch[i]),
            error_state_indicator=bool(batch.error_state_indicator[i]),
            check=False,
        )


def concat(batches: Sequence[FrameBatch]) -> FrameBatch:
    """Join batches in order: payload widths padded to the widest, channel tables merged."""
    batches = [b for b in batches if len(b)]
    if not batches:
        return empty_batch()
    if len(batches) == 1:
        return batches[0]
    width = max(b.data.shape[1] for b in batches)
    table: dict[tuple[type, Hashable], int] = {}
    codes = []
    for b in batches:
        remap = np.array([table.setdefault((type(v), v), len(table)) for v in b.channels], CHANNEL_DTYPE)
        codes.append(remap[b.channel])
    cols = {}
    for name in batches[0].columns():
        if name == "data":
            cols[name] = np.concatenate([np.pad(b.data, ((0, 0), (0, width - b.data.shape[1]))) for b in batches])
        elif name == "channel":
            cols[name] = np.concatenate(codes)
        else:
            cols[name] = np.concatenate([getattr(b, name) for b in batches])
    return FrameBatch(**cols, channels=tuple(v for _, v in table))


def frame_differences(a: FrameBatch, b: FrameBatch, limit: int = 10) -> list[str]:
    """Where two batches differ (frame index and column), at most `limit` entries; [] when they hold the same frames.

    Timestamps compare bit for bit (NaN equals NaN), payloads over each frame's length,
    channels by value (int 0 is not "0"). The verifier of the fast readers against python-can.
    """
    out: list[str] = []
    if len(a) != len(b):
        out.append(f"{len(a)} frames vs {len(b)}")
        return out
    ca, cb = a.channel_values(), b.channel_values()
    same_chan = np.array([x == y and type(x) is type(y) for x, y in zip(ca, cb)], bool)
    checks = {"channel": same_chan}
    ta, tb = a.timestamp, b.timestamp
    checks["timestamp"] = (ta.view(np.int64) == tb.view(np.int64)) | (np.isnan(ta) & np.isnan(tb))
    for name in (
        "arbitration_id",
        "length",
        "dlc",
        "is_extended",
        "is_error",
        "is_remote",
        "is_rx",
        "is_fd",
        "bitrate_switch",
        "error_state_indicator",
    ):
        checks[name] = getattr(a, name) == getattr(b, name)
    w = max(a.data.shape[1], b.data.shape[1])
    da = np.pad(a.data, ((0, 0), (0, w - a.data.shape[1])))
    db = np.pad(b.data, ((0, 0), (0, w - b.data.shape[1])))
    inside = np.arange(w)[None, :] < np.maximum(a.length, 0)[:, None]
    checks["data"] = ~((da != db) & inside).any(axis=1)
    for name, ok in checks.items():
        for i in np.flatnonzero(~ok)[: max(0, limit - len(out))]:
            out.append(f"frame {int(i)}: {name} {_show(a, name, i, ca)} vs {_show(b, name, i, cb)}")
        if len(out) >= limit:
            break
    return out


def _show(batch: FrameBatch, name: str, i: int, chans: np.ndarray) -> str:
    if name == "channel":
        return repr(chans[i])
    if name == "data":
        return batch.data[i, : max(int(batch.length[i]), 0)].tobytes().hex()
    v = getattr(batch, name)[i]
    return repr(float(v)) if name == "timestamp" else str(v)
