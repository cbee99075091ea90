"""`dvc repro` twice is a no-op even when later stages write caches into a stage's source folder.

numba (`@njit(cache=True)`) and Python write their caches under `__pycache__`
beside the source, and the `synth` stage depends on the folder `pipeline/synth`:
every `.pyc`, `.nbi` and `.nbc` a later stage wrote there (the committed dvc.lock
of the full run counts 28 files in it, 10 of them sources) changed the synth
stage's dependency hash, so a second `dvc repro` re-ran synth and `dvc.lock`
changed. `.dvcignore` now keeps caches out of every dependency folder. Oracle:
`dvc status` in a real DVC repository after the code path `ddk track` runs.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]


def _run(args: list[str], cwd: Path, env: dict) -> str:
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout + proc.stderr


def test_caches_written_by_later_stages_leave_synth_up_to_date(tmp_path: Path) -> None:
    work = tmp_path / "repo"
    for item in ("pipeline", "ddk", "dvc.yaml", ".dvcignore", ".dvc/config", ".dvc/.gitignore", ".gitignore"):
        src, dst = ROOT / item, work / item
        if src.is_dir():
            shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__"))
        elif src.exists():
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["synth"].update(episodes=1, duration_s=2, workers=1)
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    # `ddk` runs this copy's code (as in a user's checkout), so its caches land in this copy's tree
    shim = work / ".bin"
    shim.mkdir()
    (shim / "ddk").write_text(f'#!/bin/sh\nexec "{sys.executable}" -m pipeline "$@"\n')
    (shim / "ddk").chmod(0o755)
    env = {
        **os.environ,
        "DVC_NO_ANALYTICS": "1",
        "PYTHONPATH": str(work),
        "PATH": f"{shim}{os.pathsep}{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
    }
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # a user's shell writes .pyc files
    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    _run(["git", "init", "-q"], work, env)
    _run([*git, "add", "-A"], work, env)
    _run([*git, "commit", "-qm", "init"], work, env)
    _run(["dvc", "repro", "synth"], work, env)
    cache = work / "pipeline" / "synth" / "__pycache__"
    stamps = {p.name: p.stat().st_mtime_ns for p in cache.iterdir()}
    assert stamps, "the synth stage compiled its kernels with numba's cache in the source tree"
    # A checkout or rebase rewrites vehicle.py with the same content (DVC hashes content: no change),
    # but Python's cache keys on the file's mtime: the next process to import it, `ddk track`'s plant
    # here, rewrites vehicle.cpython-*.pyc beside the source.
    src = work / "pipeline" / "synth" / "vehicle.py"
    os.utime(src, (src.stat().st_atime, src.stat().st_mtime + 10.0))
    step = "from pipeline.synth import SuvPlant; p = SuvPlant(); p.reset(0.0, 0.0, 0.0, vx=5.0); p.step(0.1, 0.2); p.outputs()"
    _run([sys.executable, "-c", step], work, env)
    rewritten = [p.name for p in cache.iterdir() if p.stat().st_mtime_ns != stamps.get(p.name)]
    assert rewritten, "precondition: the plant's process rewrote a cache file beside the source"
    status = _run(["dvc", "status", "synth"], work, env)
    assert "up to date" in status.lower(), status
