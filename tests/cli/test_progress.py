"""StageProgress: plain lines in a log file at least every 30 s, driven by a fake clock (no wall time)."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest

from pipeline.cli.progress import StageProgress


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def plain(label: str = "train ddk", total: float | None = 100, **kw) -> tuple[StageProgress, io.StringIO, Clock]:
    out, clock = io.StringIO(), Clock()
    bar = StageProgress(label, total=total, unit="epochs", mode="plain", stream=out, clock=clock, heartbeat=False, **kw)
    return bar, out, clock


def run(bar: StageProgress, clock: Clock, events: list[tuple[float, float]], until: float) -> list[float]:
    """Updates at the given fake times, the heartbeat ticking every second; returns the fake time of every line."""
    times: list[float] = []
    written = [0]

    def note() -> None:
        n = bar._lines
        times.extend([clock.t] * (n - written[0]))
        written[0] = n

    events = sorted(events)
    with bar:
        note()
        t, i = 0.0, 0
        while t <= until:
            clock.t = t
            while i < len(events) and events[i][0] <= t:
                bar.update(events[i][1])
                i += 1
                note()
            bar.tick()
            note()
            t = round(t + 1.0, 6)
    note()
    return times


def test_a_line_at_least_every_30_s_even_without_updates() -> None:
    bar, out, clock = plain()
    # bursts of updates, then a 200 s silence (one long epoch): the heartbeat still writes
    rng = np.random.default_rng(0)
    events = [(float(t), float(k + 1)) for k, t in enumerate(np.sort(rng.uniform(0, 100, 40)))] + [(300.0, 50.0)]
    times = run(bar, clock, events, until=400)
    gaps = np.diff(times)
    assert len(times) > 400 / 30 and gaps.max() <= 30.0
    lines = out.getvalue().splitlines()
    assert len(lines) <= 400 / bar._every + 3  # start + ticks + end


def test_lines_say_done_of_total_detail_and_time_left() -> None:
    bar, out, clock = plain(left="upper")
    with bar:
        clock.t = 30.0
        bar.update(10, detail="train loss 1.5, val loss 0.25")
        clock.t = 60.0
        bar.update(20, detail="train loss 1.2, val loss 0.125")
    first, mid, *_, last = out.getvalue().splitlines()
    assert first == "train ddk: 0/100 epochs (0%), 0:00 elapsed"
    assert mid == "train ddk: 10/100 epochs (10%), train loss 1.5, val loss 0.25, 0:30 elapsed, <= 4:30 left"
    assert last == "train ddk: 20/100 epochs (20%), train loss 1.2, val loss 0.125, done after 1:00"


def test_updates_more_often_than_every_write_no_more_lines() -> None:
    bar, out, clock = plain(every=10.0)
    with bar:
        for k in range(1000):  # an update every 0.1 s for 100 s
            clock.t = 0.1 * (k + 1)
            bar.update(k * 0.1)
    lines = out.getvalue().splitlines()
    assert 10 <= len(lines) <= 12  # start, one per 10 s, end


def test_unknown_total_and_interrupt_say_so() -> None:
    bar, out, clock = plain("replay", total=None)
    with pytest.raises(KeyboardInterrupt), bar:
        clock.t = 12.0
        bar.update(12345)
        raise KeyboardInterrupt
    lines = out.getvalue().splitlines()
    assert lines[-1] == "replay: 12,345 epochs, interrupted after 0:12"
    assert not any(re.search(r"left", x) for x in lines)


def test_heartbeat_thread_writes_between_updates() -> None:
    """The real heartbeat thread calls tick(); with a clock that jumps 60 s per read it writes without any update."""
    out = io.StringIO()
    t = [0.0]

    def jumping() -> float:
        t[0] += 60.0
        return t[0]

    import pipeline.cli.progress as progress

    old = progress.HEARTBEAT_S
    progress.HEARTBEAT_S = 0.001
    try:
        with StageProgress("synth", total=None, mode="plain", stream=out, clock=jumping):
            while len(out.getvalue().splitlines()) < 3:
                pass
    finally:
        progress.HEARTBEAT_S = old
    assert len(out.getvalue().splitlines()) >= 4


def test_terminal_gets_a_rich_bar_not_lines() -> None:
    from rich.console import Console

    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=100)
    with StageProgress("ingest", total=3, unit="logs", console=console) as bar:
        assert bar.mode == "rich"
        bar.update(advance=1, detail="a.blf")
    with StageProgress("ingest", total=3, console=Console(file=io.StringIO(), force_terminal=False)) as bar:
        assert bar.mode == "plain"
