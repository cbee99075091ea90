"""The bad-input corpus's outcome count (issue 10): every case names its class and records its outcome.

A case is a test marked `@pytest.mark.corpus("<class>", "<outcome>")`: the class is the kind of damage, the outcome
(one of OUTCOMES) the one that damage calls for, the same for every case of a class (checked at collection). The case
asserts exactly that outcome, never "either", and then calls the `outcome` fixture with it; a case that records
nothing, or another outcome, fails, so a change from clean error to run (or back) fails a test. A known bug is a
case marked `xfail(strict=True)`: it still declares the outcome it must have, and the table shows it as xfail.
tests/conftest.py's terminal summary prints cases per class and outcome, failed ones included; with
DDK_CORPUS_TABLE=<file> the same table is also written there as Markdown.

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
CLASS, OUTCOME, EXPECTED = "corpus_class", "corpus_outcome", "corpus_expected"  # user_properties keys; tests/conftest.py tables them


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "corpus(name, outcome): a case of the bad-input corpus, of the named class, with the one outcome its damage calls for"
    )


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """One outcome per class: a class whose cases declare two outcomes is two kinds of damage, to be named apart."""
    declared: dict[str, set[str]] = {}
    for item in items:
        if (marker := item.get_closest_marker("corpus")) is not None:
            assert len(marker.args) == 2 and marker.args[1] in OUTCOMES, (item.nodeid, marker.args)
            declared.setdefault(marker.args[0], set()).add(marker.args[1])
    two = {c: sorted(o) for c, o in declared.items() if len(o) > 1}
    assert not two, f"a corpus class declares more than one outcome: {two}"


@pytest.fixture(autouse=True)
def _corpus_case(request: pytest.FixtureRequest) -> Iterator[None]:
    marker = request.node.get_closest_marker("corpus")
    assert marker is not None, "every test in tests/corpus is a corpus case: mark it @pytest.mark.corpus('<class>', '<outcome>')"
    request.node.user_properties += [(CLASS, marker.args[0]), (EXPECTED, marker.args[1])]
    yield
    failed = getattr(request.node, "_corpus_failed", False)
    recorded = [v for k, v in request.node.user_properties if k == OUTCOME]
    assert failed or recorded == [marker.args[1]], (
        f"a corpus case records exactly its declared outcome {marker.args[1]!r}, this one recorded {recorded}"
    )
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
    if rep.when == "call" and (rep.failed or call.excinfo is not None):  # an xfail's report reads skipped
        item._corpus_failed = True  # type: ignore[attr-defined]
    return rep


@pytest.fixture()
def declared(request: pytest.FixtureRequest) -> str:
    """The outcome this case's class declares: what the case must assert (it never branches on the exit code)."""
    marker = request.node.get_closest_marker("corpus")
    assert marker is not None
    return str(marker.args[1])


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
