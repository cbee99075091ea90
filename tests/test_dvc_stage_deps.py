"""Every dvc.yaml stage depends on the code it runs, so that `dvc repro` re-runs a stage whose code changed.

For each stage, a fresh interpreter imports what the stage's command imports (every `import` statement of its
CLI module, those inside the command's function included) and the modules the stage loads by name at run time
(ddk.registry's model loaders for the stages that load trained models). Oracle: that interpreter's own
`sys.modules`, by file: every module under pipeline/ or ddk/ it loaded is covered by one of the stage's deps
(the file itself, or a folder above it). Left out, as dvc.yaml's header says: other commands' CLI modules, the
CLI's command table and progress display, the error classes and the package docstrings, none of which can
change what a stage writes.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]

CLI = {
    "synth": "synth",
    "ingest": "ingest",
    "ingest_csv": "ingest",
    "episodes": "episodes",
    "train": "train",
    "baseline": "baselines",
    "evaluate": "evaluate",
    "replay": "replay",
    "track": "track",
    "report": "report",
    "export": "export",
}
# Modules a stage loads by name through ddk.registry (import_module of a loader's module, no import statement):
# evaluate loads every kind it is given (all of the registry's loaders), replay the Koopman model, track the
# Koopman model and the physics plant.
LOADS_ALL_MODELS = {"evaluate"}
LOADED_BY_NAME = {"export": ["ddk.model"], "replay": ["ddk.model"], "track": ["ddk.model", "ddk.baselines.physics"]}
EXEMPT = {
    "pipeline/__init__.py",
    "ddk/__init__.py",
    "pipeline/errors.py",
    "ddk/errors.py",
    "pipeline/cli/__init__.py",
    "pipeline/cli/_commands.py",
    "pipeline/cli/progress.py",
}

PROBE = """
import importlib, json, sys
for name in sys.argv[2:]:
    importlib.import_module(name)
if sys.argv[1] == "models":
    from ddk import registry
    registry._import_builtin()
    for loader in registry.LOADERS.values():
        importlib.import_module(loader.split(":")[0])
files = sorted({m.__file__ for n, m in list(sys.modules.items()) if n.split(".")[0] in ("pipeline", "ddk") and getattr(m, "__file__", None)})
print(json.dumps(files))
"""


def _imports(module_file: Path) -> list[str]:
    """Every pipeline/ddk module an import statement of the file names (anywhere in it, function bodies included)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(module_file.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            for a in node.names:  # `from pipeline import readers`: a submodule
                sub = ROOT / Path(*node.module.split("."), a.name)
                if sub.with_suffix(".py").is_file() or (sub / "__init__.py").is_file():
                    names.add(f"{node.module}.{a.name}")
    return sorted(n for n in names if n.split(".")[0] in ("pipeline", "ddk"))


def _deps(stage: str) -> list[str]:
    body = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"][stage]
    return [d for d in body.get("do", body).get("deps", []) if not str(d).startswith("$")]


@pytest.mark.parametrize("stage", sorted(CLI))
def test_every_module_a_stage_runs_is_one_of_its_deps(stage: str) -> None:
    cli = CLI[stage]
    entry = [f"pipeline.cli.{cli}", *_imports(ROOT / "pipeline" / "cli" / f"{cli}.py"), *LOADED_BY_NAME.get(stage, [])]
    res = subprocess.run(
        [sys.executable, "-c", PROBE, "models" if stage in LOADS_ALL_MODELS else "-", *entry], capture_output=True, text=True, cwd=ROOT, check=True
    )
    loaded = [str(Path(f).resolve().relative_to(ROOT)) for f in json.loads(res.stdout)]
    assert f"pipeline/cli/{cli}.py" in loaded  # the probe sees the stage's own code at all
    own = {f"pipeline/cli/{cli}.py", "pipeline/cli/_common.py"}
    deps = _deps(stage)
    uncovered = [
        f
        for f in loaded
        if f not in EXEMPT
        and not (f.startswith("pipeline/cli/") and f not in own)
        and not any(f == d or f.startswith(d.rstrip("/") + "/") for d in deps)
    ]
    assert not uncovered, f"dvc.yaml stage {stage} runs these modules but does not depend on them: {uncovered}"
    missing = [d for d in deps if d.startswith(("pipeline/", "ddk/")) and not (ROOT / d).exists()]
    assert not missing, f"dvc.yaml stage {stage} depends on code that does not exist: {missing}"
