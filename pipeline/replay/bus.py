"""Replay a CAN log onto a bus with its recorded timing, and receive it back into a stream consumer.

Two halves that only meet on the bus:

- the *sender* reads the log with python-can (through `pipeline.readers.can_log`, so it
  sees exactly the frames batch ingest sees) and sends them with their recorded timing
  (`can.MessageSync`), `speed` times real time, or as fast as possible (`speed = 0`);
- the *receiver* (`StreamListener`) is a thread on a second bus handle that hands the
  frames to a `FrameConsumer` (the streaming evaluation of `pipeline.replay.stream`): each
  turn, every frame queued on the bus so far, in one call.

Timestamps. The consumer works on the log's clock, so that the streaming grid is the
batch grid. python-can's virtual interface keeps a sent message's timestamp
(`preserve_timestamps`); other interfaces (socketcan ...) stamp frames on receipt, so
with `clock="log"` the receiver re-attaches the recorded timestamp of the frame the
sender sent (frames of one id and payload arrive in send order). `clock="bus"` keeps
the interface's receive stamps: what a live car gives, usable only in real time.

Backpressure. The receiver's virtual bus has a bounded queue and the virtual
interface blocks the sender while it is full, so as-fast-as-possible replay runs at
the receiver's pace and drops nothing; any frame that still does not make it (a send
the interface refuses, a frame that never arrives) is counted by reason.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
import uuid
from collections import defaultdict, deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import can
from can.typechecking import Channel

from pipeline.errors import ConfigError, LogFormatError, PipelineError
from pipeline.readers.can_log import empty_log_problem
from pipeline.readers.frames import FrameBatch, to_messages
from pipeline.readers.registry import read_can_log
from pipeline.replay.config import ReplayConfig


class FrameConsumer(Protocol):
    """What the receiver feeds; `pipeline.replay.stream.StreamEvaluator` is the real one."""

    def feed_batch(self, msgs: Sequence[can.Message]) -> None: ...

    def finish(self) -> None: ...


# ---------------------------------------------------------------- bus and frames


def open_bus(interface: str, channel: str | int | None, *, queue_size: int = 0, receive_own: bool = False) -> can.BusABC:
    """A python-can bus handle; a bad interface or channel is a ConfigError, not a traceback."""
    kwargs: dict = {}
    if interface == "virtual":
        # preserve_timestamps: the log's own stamps travel with the frame;
        # rx_queue_size: bounded queue whose `put` blocks the sender when full (backpressure).
        kwargs = {"preserve_timestamps": True, "rx_queue_size": queue_size}
    try:
        return can.Bus(interface=interface, channel=channel, receive_own_messages=receive_own, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise ConfigError(f"replay: cannot open CAN interface {interface!r} channel {channel!r}: {exc}") from None


def messages_from_batch(batch: FrameBatch) -> Iterator[can.Message]:
    """python-can messages of a `FrameBatch`, in its order, with their recorded channel and direction (`to_messages`)."""
    return to_messages(batch)


def paced(messages: Iterable[can.Message], speed: float, skip_s: float = 60.0) -> Iterator[can.Message]:
    """The messages at their recorded timing times `speed` (`can.MessageSync`); 0 = no waiting.

    MessageSync paces by the timestamps it is given; for speed != 1 it is given
    copies with the time axis compressed, and the original message is yielded.
    """
    if speed == 0:
        yield from messages
        return
    pending: deque[can.Message] = deque()

    def scaled() -> Iterator[can.Message]:
        t0: float | None = None
        for m in messages:
            if t0 is None:
                t0 = m.timestamp
            pending.append(m)
            yield can.Message(timestamp=t0 + (m.timestamp - t0) / speed, check=False)

    for _ in can.MessageSync(scaled(), timestamps=True, skip=skip_s / speed):
        yield pending.popleft()


class TimestampRestorer:
    """Puts the recorded bus, direction (and timestamp) back on frames the interface changed on the way.

    Every interface stamps the channel it sent on and marks a received frame rx;
    python-can's virtual one keeps the sent timestamp, others (socketcan ...) stamp
    frames on receipt. The stream must see what the log recorded (the profile's
    bus and direction rules apply to it), so the sender records each frame's
    channel, direction and time, and the receiver puts them back: a bus keeps the
    order of frames from one sender, so the k-th received frame with a given id and
    payload is the k-th sent one. `timestamps=False` keeps the interface's times
    (the virtual interface already keeps the log's; clock "bus" wants the receive times).
    """

    def __init__(self, timestamps: bool = True) -> None:
        self._sent: dict[tuple, deque[tuple[float, Channel | None, bool]]] = defaultdict(deque)
        self._lock = threading.Lock()
        self.timestamps = timestamps
        self.unmatched = 0

    @staticmethod
    def _key(msg: can.Message) -> tuple:
        return (msg.arbitration_id, msg.is_extended_id, msg.is_error_frame, bytes(msg.data))

    def sent(self, msg: can.Message) -> None:
        with self._lock:
            self._sent[self._key(msg)].append((msg.timestamp, msg.channel, msg.is_rx))

    def restore(self, msg: can.Message) -> bool:
        with self._lock:
            q = self._sent.get(self._key(msg))
            if not q:
                self.unmatched += 1  # a frame we did not send (another node on the bus)
                return False
            t, msg.channel, msg.is_rx = q.popleft()
            if self.timestamps:
                msg.timestamp = t
            return True


class StreamListener:
    """Takes frames off the receiving bus in its own thread and feeds the consumer there.

    Each turn it waits for one frame, then takes every frame already queued (up to
    `max_batch`) and hands them to the consumer in one `feed_batch` call: when the
    consumer keeps up (real time) that is a frame or two; when frames pile up (as fast
    as possible) the consumer gets them all and processes their 20 ms steps as one
    chunk, instead of paying its per-chunk cost once per step.

    An exception in the consumer is kept and re-raised in the main thread by `run_replay`.
    """

    def __init__(self, bus: can.BusABC, consumer: FrameConsumer, restorer: TimestampRestorer | None = None, max_batch: int = 65536) -> None:
        self.bus = bus
        self.consumer = consumer
        self.restorer = restorer
        self.max_batch = max(int(max_batch), 1)
        self.received = 0
        self.foreign = 0  # frames not sent by this replay (clock "log" on a shared bus): not fed
        self.largest_batch = 0
        self.busy = False  # the consumer is processing a batch (`_drain` does not time out meanwhile)
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ddk-replay-receiver", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        # no timeout: the consumer must be done with its last batch before `finish`
        # (a batch is bounded by max_batch frames, so this is short)
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def _run(self) -> None:
        recv, cap = self.bus.recv, self.max_batch
        try:
            while not self._stop.is_set():
                msg = recv(0.05)
                if msg is None:
                    continue
                batch = [msg]
                while len(batch) < cap:
                    msg = recv(0.0)
                    if msg is None:
                        break
                    batch.append(msg)
                self._feed(batch)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
            self.error = exc

    def _feed(self, batch: list[can.Message]) -> None:
        n = len(batch)
        self.largest_batch = max(self.largest_batch, n)
        if self.restorer is not None:
            # clock "log" on a re-stamping interface: frames this replay did not send are not fed
            mine = [m for m in batch if self.restorer.restore(m) or not self.restorer.timestamps]
            self.foreign += n - len(mine)
            batch = mine
        if batch:
            self.busy = True
            try:
                self.consumer.feed_batch(batch)
            finally:
                self.busy = False
        self.received += n  # counted once fed, so `_drain` also waits for the consumer

    def finish(self) -> None:
        self.consumer.finish()


@contextlib.contextmanager
def ctrl_c_sets(stop: threading.Event) -> Iterator[threading.Event]:
    """While inside, Ctrl-C (SIGINT) sets `stop` instead of raising KeyboardInterrupt.

    So a replay interrupted at any point (sending, draining, between logs, a second
    Ctrl-C during the cleanup) still finishes its consumer and returns what it has.
    Only in the main thread and only over Python's default handler (a caller's own
    handler is left alone).
    """
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield stop
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: stop.set())
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


# ---------------------------------------------------------------- the run


@dataclass(frozen=True)
class ReplayProgress:
    sent: int
    total: int
    received: int
    elapsed_s: float


@dataclass
class ReplayRun:
    """What the bus side of a replay saw (the consumer holds the evaluation)."""

    log: str
    interface: str
    channel: str | int | None
    speed: float
    clock: str
    frames_read: int
    frames_sent: int
    frames_received: int
    dropped: dict[str, int]
    wall_s: float
    interrupted: bool
    largest_batch: int = 0  # most frames the receiver took off the bus in one turn (1-2: it kept up)

    def to_dict(self) -> dict:
        return {
            "log": self.log,
            "interface": self.interface,
            "channel": self.channel,
            "speed": self.speed,
            "clock": self.clock,
            "frames_read": self.frames_read,
            "frames_sent": self.frames_sent,
            "frames_received": self.frames_received,
            "dropped": dict(self.dropped),
            "wall_s": self.wall_s,
            "frames_per_s": self.frames_received / self.wall_s if self.wall_s > 0 else float("nan"),
            "interrupted": self.interrupted,
            "largest_receive_batch": self.largest_batch,
        }


def run_replay(
    log: str | Path,
    consumer: FrameConsumer,
    cfg: ReplayConfig,
    *,
    stop: threading.Event | None = None,
    on_progress: Callable[[ReplayProgress], None] | None = None,
    progress_every_s: float = 0.1,
    time_zone: str = "UTC",
) -> ReplayRun:
    """Replay `log` onto the configured bus and feed what arrives on it to `consumer`.

    Ctrl-C (in the main thread: `ctrl_c_sets`) or `stop` ends the replay early;
    the consumer is still finished, so it keeps what it has, and the run says
    `interrupted`. Errors raised by the consumer (in the receiver thread) are re-raised here.
    """
    stop = stop if stop is not None else threading.Event()
    with ctrl_c_sets(stop):
        return _run_replay(Path(log), consumer, cfg, stop, on_progress, progress_every_s, time_zone)


def _run_replay(
    log: Path,
    consumer: FrameConsumer,
    cfg: ReplayConfig,
    stop: threading.Event,
    on_progress: Callable[[ReplayProgress], None] | None,
    progress_every_s: float,
    time_zone: str = "UTC",
) -> ReplayRun:
    batch, stats = read_can_log(log, time_zone=time_zone)
    if not len(batch):  # nothing would run: say why rather than write an empty summary
        raise LogFormatError(log, empty_log_problem(log, stats))
    frames_read = len(batch)
    virtual = cfg.interface == "virtual"
    channel = cfg.channel if cfg.channel is not None or not virtual else f"ddk-replay-{uuid.uuid4().hex[:12]}"
    # the recorded bus and direction always come back; the recorded time with clock "log" where the interface re-stamps
    restorer = TimestampRestorer(timestamps=cfg.clock == "log" and not virtual)

    rx = open_bus(cfg.interface, channel, queue_size=cfg.queue_size)
    try:
        tx = open_bus(cfg.interface, channel)
    except PipelineError:
        rx.shutdown()
        raise
    listener = StreamListener(rx, consumer, restorer)
    dropped: dict[str, int] = defaultdict(int)
    sent = 0
    interrupted = False
    t_start = time.perf_counter()
    listener.start()
    try:
        try:
            last_report = 0.0
            for msg in paced(messages_from_batch(batch), cfg.speed, cfg.skip_s):
                if stop.is_set() or listener.error is not None:
                    interrupted = stop.is_set()
                    break
                if msg.is_error_frame and not virtual:
                    dropped["error_frame_not_sendable"] += 1  # real interfaces cannot transmit error frames
                    continue
                if restorer is not None:
                    restorer.sent(msg)
                msg.channel = None  # sent on this bus (socketcan would route a named channel elsewhere); restored on receipt
                if _send(tx, msg, cfg):
                    sent += 1
                else:
                    dropped["send_failed"] += 1
                now = time.perf_counter()
                if on_progress is not None and now - last_report >= progress_every_s:
                    last_report = now
                    on_progress(ReplayProgress(sent, frames_read, listener.received, now - t_start))
            _drain(listener, sent, cfg.drain_timeout_s, stop)
            if stop.is_set() and listener.received < sent:
                interrupted = True  # stopped while frames were still on their way
        except KeyboardInterrupt:
            interrupted = True
    finally:
        listener.stop()
        tx.shutdown()
        rx.shutdown()
    if listener.error is not None:
        raise listener.error
    lost = sent - listener.received
    if lost > 0 and not interrupted:
        dropped["lost_on_bus"] += lost
    if listener.foreign:
        dropped["foreign_frame"] += listener.foreign
    listener.finish()
    wall = time.perf_counter() - t_start
    if on_progress is not None:
        on_progress(ReplayProgress(sent, frames_read, listener.received, wall))
    return ReplayRun(
        log=str(log),
        interface=cfg.interface,
        channel=None if virtual and cfg.channel is None else channel,
        speed=float(cfg.speed),
        clock=cfg.clock,
        frames_read=frames_read,
        frames_sent=sent,
        frames_received=listener.received,
        dropped=dict(dropped),
        wall_s=wall,
        interrupted=interrupted,
        largest_batch=listener.largest_batch,
    )


def _send(bus: can.BusABC, msg: can.Message, cfg: ReplayConfig) -> bool:
    # A real interface refuses sends while its transmit buffer is full (ENOBUFS): wait and retry.
    for attempt in range(cfg.send_retries + 1):
        try:
            bus.send(msg, timeout=cfg.send_timeout_s)
            return True
        except can.CanOperationError:
            time.sleep(min(0.001 * 2**attempt, 0.05))
    return False


def _drain(listener: StreamListener, sent: int, timeout_s: float, stop: threading.Event | None) -> None:
    """Wait until every sent frame has been received, or nothing has arrived for `timeout_s`."""
    last, t_last = listener.received, time.perf_counter()
    while listener.received < sent and listener.error is None and not (stop is not None and stop.is_set()):
        time.sleep(0.002)
        if listener.received != last or listener.busy:
            last, t_last = listener.received, time.perf_counter()
        elif time.perf_counter() - t_last > timeout_s:
            return
