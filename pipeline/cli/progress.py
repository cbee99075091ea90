"""One progress display for every long stage: a rich bar on a terminal, plain lines in a log file.

Under `dvc repro` (or `ddk ... 2> log`) the output is not a terminal, and a rich bar would either
draw nothing or flood the file with redraws. There, `StageProgress` writes a plain line instead:
when it starts, on an update once `every` seconds have passed since the last line, on a heartbeat
in between (so that a silent stretch, such as one long epoch, still shows a line at least every
`every` seconds), and when it finishes. Each line says what is done out of what, the stage's own
detail (validation loss, frames, ...), the time elapsed and, where a total is known, the time left.

The clock is a parameter, so tests drive the plain lines with a fake clock and `tick()` instead
of waiting on wall time.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import IO, TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress, TaskID

# Plain lines at least this often (the contract is "at least every 30 s"; the heartbeat's
# granularity and a slow update can add a little, so the default leaves room).
EVERY_S = 10.0
HEARTBEAT_S = 1.0
# DDK_PROGRESS=plain forces plain lines on a terminal, =rich forces bars, =off silences both.
MODES = ("auto", "rich", "plain", "off")


def _clock_text(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def _number(x: float) -> str:
    return f"{int(x):,}" if float(x).is_integer() else f"{x:,.3g}"


class StageProgress:
    """Progress of one stage: `update(...)` from the stage's callback; use as a context manager.

    label: what runs ("train ddk"); unit: what is counted ("epochs", "logs"); total: how many
    (None: unknown). left="upper": the time left is an upper bound (early stopping may end sooner).
    """

    def __init__(
        self,
        label: str,
        total: float | None = None,
        *,
        unit: str = "",
        console: Console | None = None,
        mode: str | None = None,
        stream: IO[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
        every: float = EVERY_S,
        heartbeat: bool = True,
        left: str = "estimate",
    ) -> None:
        self.label, self.unit, self.total = label, unit, total
        self.completed: float = 0.0
        self.detail = ""
        self.left = left
        self._clock, self._every = clock, float(every)
        self._stream = stream
        self._console = console
        self._lock = threading.Lock()
        self._start = self._last = clock()
        self._lines = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._heartbeat = heartbeat
        self._bar: Progress | None = None
        self._task: TaskID | None = None
        mode = mode or os.environ.get("DDK_PROGRESS", "auto")
        if mode not in MODES:
            mode = "auto"
        if mode == "auto":
            terminal = console.is_terminal if console is not None else (stream or sys.stderr).isatty()
            mode = "rich" if terminal else "plain"
        self.mode = mode

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> StageProgress:
        self._start = self._last = self._clock()
        if self.mode == "rich":
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[detail]}")]
            self._bar = Progress(*columns, TimeElapsedColumn(), TimeRemainingColumn(), console=self._console, transient=True)
            self._bar.start()
            self._task = self._bar.add_task(self.label, total=self.total, detail="")
        elif self.mode == "plain":
            self._emit(self._clock())
            if self._heartbeat:
                self._thread = threading.Thread(target=self._beat, name="ddk-progress", daemon=True)
                self._thread.start()
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._bar is not None:
            self._bar.stop()
        elif self.mode == "plain":
            with self._lock:
                now = self._clock()
                end = "done" if kind is None else ("interrupted" if issubclass(kind, KeyboardInterrupt) else "failed")
                self._write(self.line(now, end=end))

    # ------------------------------------------------------------------ updates

    def update(
        self,
        completed: float | None = None,
        *,
        total: float | None = None,
        advance: float | None = None,
        detail: str | None = None,
        label: str | None = None,
    ) -> None:
        with self._lock:
            if total is not None:
                self.total = total
            if completed is not None:
                self.completed = float(completed)
            if advance is not None:
                self.completed += float(advance)
            if detail is not None:
                self.detail = detail
            if label is not None:
                self.label = label
            if self._bar is not None and self._task is not None:
                self._bar.update(self._task, completed=self.completed, total=self.total, detail=self.detail, description=self.label)
            elif self.mode == "plain":
                now = self._clock()
                if now - self._last >= self._every:
                    self._emit(now)

    def tick(self) -> None:
        """The heartbeat: a plain line when `every` seconds have passed without one."""
        with self._lock:
            now = self._clock()
            if self.mode == "plain" and now - self._last >= self._every:
                self._emit(now)

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            self.tick()

    # ------------------------------------------------------------------ plain lines

    def line(self, now: float, end: str | None = None) -> str:
        elapsed = now - self._start
        parts = [self.label + ":"]
        if self.total:
            pct = 100.0 * self.completed / self.total
            parts.append(f"{_number(self.completed)}/{_number(self.total)} {self.unit} ({pct:.0f}%)".replace("  ", " "))
        elif self.completed:
            parts.append(f"{_number(self.completed)} {self.unit}".rstrip())
        if self.detail:
            parts.append(self.detail)
        timing = f"{_clock_text(elapsed)} elapsed"
        if end is not None:
            timing = f"{end} after {_clock_text(elapsed)}"
        elif self.total and self.completed > 0 and self.completed < self.total:
            left = elapsed / self.completed * (self.total - self.completed)
            timing += f", {'<= ' if self.left == 'upper' else '~'}{_clock_text(left)} left"
        parts.append(timing)
        return " ".join(p for p in parts[:1]) + " " + ", ".join(parts[1:])

    def _emit(self, now: float) -> None:
        self._last = now
        self._write(self.line(now))

    def _write(self, text: str) -> None:
        self._lines += 1
        stream = self._stream or sys.stderr
        print(text, file=stream, flush=True)


__all__ = ["EVERY_S", "StageProgress"]
