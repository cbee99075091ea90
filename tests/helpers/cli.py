"""The real `ddk` CLI in-process (typer's runner) and the outcome classes of the bad-input corpus.

Every bad input ends in one of two ways:
- a clean error: exit 2, the last line `error: <file>: <problem>`, no traceback;
- a run that keeps what is good: exit 0, every dropped item counted by reason in the stage's report.
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass
from pathlib import Path

from typer.testing import CliRunner


@dataclass(frozen=True)
class Outcome:
    code: int
    lines: list[str]  # non-empty output lines (stdout and stderr together)
    exception: BaseException | None  # what escaped the CLI (SystemExit is its normal way out)

    @property
    def last(self) -> str:
        return self.lines[-1] if self.lines else ""

    def describe(self) -> str:
        tb = ""
        if self.exception is not None and not isinstance(self.exception, SystemExit):
            tb = "".join(traceback.format_exception(self.exception))
        return f"exit {self.code}\n" + "\n".join(self.lines[-8:]) + ("\n" + tb if tb else "")


def ddk(*args: str | Path) -> Outcome:
    from pipeline.cli import app

    res = CliRunner().invoke(app, [str(a) for a in args])
    return Outcome(res.exit_code, [x for x in res.output.splitlines() if x.strip()], res.exception)


def clean_error(out: Outcome, file: str | Path, *words: str) -> None:
    """Exit 2 and one last line `error: <file>: ...` holding each of `words` (no traceback anywhere)."""
    assert out.code == 2, out.describe()
    assert out.exception is None or isinstance(out.exception, SystemExit), out.describe()
    assert not any("Traceback" in x for x in out.lines), out.describe()
    assert out.last.startswith(f"error: {file}: "), out.describe()
    for w in words:
        assert w in out.last, (w, out.describe())
