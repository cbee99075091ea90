"""Lean start-up: the commands that need no model never import torch; Ctrl-C during the imports is one line, exit 130."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]


def imported(code: str) -> set[str]:
    """Top-level packages imported by `code`, run in a fresh interpreter (python -X importtime)."""
    res = subprocess.run([sys.executable, "-X", "importtime", "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    names = set()
    for line in res.stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            names.add(line.rsplit("|", 1)[1].strip().split(".")[0])
    return names


@pytest.mark.parametrize(
    "code",
    [
        "from pipeline.cli import app",
        "import pipeline.cli.ingest",
        "import pipeline.cli.synth",
        "import pipeline.cli.episodes",
        "import pipeline.cli.train",
    ],
)
def test_importing_a_command_module_imports_no_torch(code: str) -> None:
    names = imported(code)
    assert "typer" in names  # the probe sees imports at all
    assert "torch" not in names and "numpy" not in names


def test_help_lists_every_command_without_torch() -> None:
    code = "import sys; sys.argv = ['ddk', '--help']\nfrom pipeline.cli import main\ntry:\n    main()\nexcept SystemExit:\n    pass"
    names = imported(code)
    assert "torch" not in names and "can" not in names and "pandas" not in names


def test_ingest_episodes_synth_never_import_torch(tmp_path: Path) -> None:
    """The stages run in-process up to their config check; what they imported by then includes their library, not torch."""
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"ingest": {"workers": 0}, "episodes": {"seed": "x"}, "synth": {"episodes": 0}}))
    for argv in (["ingest", "--logs", str(tmp_path)], ["episodes", "--ingested", str(tmp_path), "--out", str(tmp_path / "e")], ["synth"]):
        code = (
            f"import sys; sys.argv = ['ddk', *{argv!r}, '--params', {str(params)!r}]\n"
            "from pipeline.cli import main\ntry:\n    main()\nexcept SystemExit as e:\n    assert e.code == 2, e.code"
        )
        names = imported(code)
        assert "pipeline" in names and "torch" not in names, argv


@pytest.mark.slow
def test_a_real_synth_ingest_episodes_run_never_imports_torch(tmp_path: Path) -> None:
    """The three stages run to the end, in one interpreter, on the shipped params (shrunk to 4 drives x 30 s):
    each exits 0 and its output exists; torch (and safetensors, which only model folders need) never entered
    `sys.modules`. The oracle is the interpreter's own module table after the real work, not only after start-up."""
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["synth"].update(episodes=4, duration_s=30, workers=1)
    params["ingest"].update(workers=1)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    code = (
        "import json, sys\nfrom pipeline.cli import main\n"
        "def run(*argv):\n"
        "    sys.argv = ['ddk', *argv]\n"
        "    try:\n        main()\n    except SystemExit as e:\n        assert e.code in (0, None), (argv, e.code)\n"
        "run('synth', '--params', 'params.yaml', '--out', 'data/synth')\n"
        "run('ingest', '--params', 'params.yaml', '--out', 'data/ingested')\n"
        "run('episodes', '--ingested', 'data/ingested', '--out', 'data/episodes', '--params', 'params.yaml')\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'safetensors'))))"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DDK_PROGRESS": "plain"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    for out in ("data/synth", "data/ingested", "data/episodes"):
        assert (tmp_path / out / "manifest.json").is_file(), out
    assert res.stdout.splitlines()[-1] == "[]"


def test_ctrl_c_during_startup_imports_is_one_line_exit_130() -> None:
    # KeyboardInterrupt raised by an import inside `main` (as a Ctrl-C while typer loads would)
    code = (
        "import builtins\nreal = builtins.__import__\n"
        "def imp(name, *a, **k):\n    if name == 'typer':\n        raise KeyboardInterrupt\n    return real(name, *a, **k)\n"
        "builtins.__import__ = imp\nimport sys; sys.argv = ['ddk', 'ingest', '--help']\nfrom pipeline.cli import main\nmain()"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 130
    assert res.stderr.splitlines() == ["interrupted"]


@pytest.mark.skipif(os.name != "posix", reason="SIGINT to a child")
@pytest.mark.parametrize(
    "moment",
    [
        r"\|\s+pipeline\.cli\s*$",  # the entry point is imported; `main` may not have started yet (pipeline/__main__.py covers that gap)
        r"\|\s+typer\s*$",  # an -X importtime line from inside `main`: the start-up imports go on (rich, the commands)
        r"^synth: .*simulating",  # a plain progress line: deep in the simulation
    ],
)
def test_real_sigint_at_any_moment_is_one_line_exit_130(tmp_path: Path, moment: str) -> None:
    """A real SIGINT at three moments of `python -m pipeline synth`: one line, exit 130, never a traceback.

    The moments are found from the child's own output (`-X importtime` lines, plain progress lines),
    so they do not depend on the machine's speed: the signal is sent only after the child has said
    it got there, and every instant after `pipeline.cli` is imported is covered (pipeline/__main__.py
    wraps both the import and the call of `main`). Before that (the interpreter's start, importing
    `pipeline`, a module with nothing in it) a Ctrl-C is Python's own.
    """
    import re

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"synth": {"episodes": 2, "duration_s": 3000, "workers": 1}}))
    proc = subprocess.Popen(
        [sys.executable, "-X", "importtime", "-m", "pipeline", "synth", "--params", str(params), "--out", str(tmp_path / "s")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "DDK_PROGRESS": "plain"},
        # A child inherits an ignored SIGINT (pytest started as a background job of a non-interactive shell,
        # as `make test &` does) and would then never see the signal: give it the disposition a terminal gives.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert proc.stderr is not None
    pattern = re.compile(moment)
    try:
        for line in proc.stderr:
            if pattern.search(line):
                break
        else:
            raise AssertionError(f"the child ended before {moment!r}")
        proc.send_signal(signal.SIGINT)
        rest = proc.stderr.read()
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    said = [x for x in rest.splitlines() if x.strip() and not x.startswith(("import time:", "synth: "))]
    assert proc.returncode == 130, rest[-2000:]
    assert said == ["interrupted"], said
