"""Seal hand-made stage outputs as their stage would (the artifacts layer refuses unsealed folders)."""

from __future__ import annotations

import shutil
from pathlib import Path

from pipeline.artifacts.folder import MANIFEST, FolderWriter


def seal(folder: Path, stage: str) -> Path:
    """Write `folder` anew through the stage writer (its files copied in, manifest last)."""
    folder = Path(folder)
    files = [p for p in sorted(folder.rglob("*")) if p.is_file() and p.name != MANIFEST and not p.relative_to(folder).as_posix().startswith(".")]
    with FolderWriter(folder, stage) as w:
        for p in files:
            dst = w.path / p.relative_to(folder)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(p, dst)
    return folder
