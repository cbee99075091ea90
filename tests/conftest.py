"""Suite-wide hooks. The bad-input corpus's table (tests/corpus/conftest.py marks and records the cases) is printed
here: this conftest is loaded by the main process too, which under xdist collects nothing itself, so a hook in
tests/corpus/conftest.py would print nothing in a full `pytest -n 2` run."""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path
from typing import cast

import pytest

CLASS, OUTCOME, EXPECTED = "corpus_class", "corpus_outcome", "corpus_expected"  # user_properties keys of a corpus case's report


def table(reports: list[pytest.TestReport]) -> list[tuple[str, str, int]]:
    """(class, outcome, cases): a passed case under the outcome it asserted, a known bug (strict xfail) under the
    outcome it must have with `(xfail)`, anything else FAILED."""
    count: Counter[tuple[str, str]] = Counter()
    for rep in reports:
        props = cast("dict[str, str]", dict(rep.user_properties))  # CLASS and OUTCOME are recorded as str
        if CLASS not in props:
            continue
        if hasattr(rep, "wasxfail") and rep.skipped:
            what = f"{props.get(EXPECTED, '?')} (xfail)"
        else:
            what = props.get(OUTCOME, "FAILED") if rep.passed else "FAILED"
        count[(props[CLASS], what)] += 1
    return [(c, o, n) for (c, o), n in sorted(count.items())]


def pytest_terminal_summary(terminalreporter) -> None:  # noqa: ANN001 (pytest's TerminalReporter)
    keys = ("passed", "failed", "xfailed")
    reports = [r for key in keys for r in terminalreporter.stats.get(key, []) if getattr(r, "when", None) == "call"]
    rows = table(reports)
    if not rows:
        return
    terminalreporter.section("bad-input corpus: cases per class and outcome")
    width = max(len(c) for c, _, _ in rows)
    for c, o, n in rows:
        terminalreporter.write_line(f"{c:<{width}}  {o:<30} {n:>4}")
    terminalreporter.write_line(f"{'total':<{width}}  {'':<30} {sum(n for _, _, n in rows):>4}")
    if path := os.environ.get("DDK_CORPUS_TABLE"):
        lines = ["| class | outcome | cases |", "|---|---|---|", *(f"| {c} | {o} | {n} |" for c, o, n in rows)]
        lines.append(f"| total | | {sum(n for _, _, n in rows)} |")
        Path(path).write_text("\n".join(lines) + "\n")
