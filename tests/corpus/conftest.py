"""The bad-input corpus's outcome count (issue 10): every case names its class and records its outcome.

A case is a test marked `@pytest.mark.corpus("<class>")`; it calls the `outcome` fixture once with what happened
(one of OUTCOMES) after asserting it, so the count is of asserted outcomes only. A case that records nothing fails
(by construction: no case without a stated outcome). tests/conftest.py's terminal summary prints cases per class
and outcome, failed ones included; with DDK_CORPUS_TABLE=<file> the same table is also written there as Markdown.

    nice -n 15 .venv/bin/pytest -q tests/corpus        # the table is printed at the end
"""

from __future__ import annotations

import json
from collections.abc import Callable, Generator, Iterator
from pathlib import Path

import pytest

from tests.helpers.cli import Outcome

OUTCOMES = (
    "clean error",  # exit 2, one line `error: <file>: <problem>`, no traceback
    "run, rejects counted",  # exit 0, every dropped item counted by reason, the damage local
    "run, same data",  # exit 0 on a damage that changes nothing read: the stage's output equals the clean run's
    "run, correct rows",  # exit 0 on input that must be accepted: rows equal to the oracle's
)
CLASS, OUTCOME = "corpus_class", "corpus_outcome"  # user_properties keys; tests/conftest.py tables them


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "corpus(name): a case of the bad-input corpus, of the named class (issue 10)")


@pytest.fixture(autouse=True)
def _corpus_case(request: pytest.FixtureRequest) -> Iterator[None]:
    marker = request.node.get_closest_marker("corpus")
    assert marker is not None, "every test in tests/corpus is a corpus case: mark it @pytest.mark.corpus('<class>')"
    request.node.user_properties.append((CLASS, marker.args[0]))
    yield
    failed = getattr(request.node, "_corpus_failed", False)
    recorded = [v for k, v in request.node.user_properties if k == OUTCOME]
    assert failed or len(recorded) == 1, f"a corpus case records exactly one outcome, this one recorded {recorded}"
    tmp = request.node.funcargs.get("tmp_path") if hasattr(request.node, "funcargs") else None
    if not failed and tmp is not None:
        _every_frame_accounted(Path(tmp))


def _every_frame_accounted(root: Path) -> None:
    """Every ingest report.json a case left: frames_read == decoded + rejected, per log, per CAN source and in total (issue 20)."""
    for path in sorted(root.rglob("report.json")):
        rep = json.loads(path.read_text())
        if not isinstance(rep, dict) or "logs" not in rep or "total" not in rep:
            continue  # another stage's report
        for log in [*rep["logs"], rep["total"]]:
            if log.get("error") is not None or "frames_read" not in log:
                continue
            assert log["frames_read"] == log["frames_decoded"] + sum(log["rejected"].values()), (str(path), log.get("log"))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    rep = yield
    if rep.when == "call" and rep.failed:
        item._corpus_failed = True  # type: ignore[attr-defined]
    return rep


@pytest.fixture()
def outcome(request: pytest.FixtureRequest) -> Callable[[str, Outcome | None], None]:
    """`outcome(what, res)`: record the asserted outcome of this case (and check, once more, no traceback in `res`)."""

    def record(what: str, res: Outcome | None = None) -> None:
        assert what in OUTCOMES, what
        if res is not None:
            assert not any("Traceback" in x for x in res.lines), res.describe()
            assert res.exception is None or isinstance(res.exception, SystemExit), res.describe()
        request.node.user_properties.append((OUTCOME, what))

    return record
