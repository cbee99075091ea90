"""The file format every model folder shares: config.json sealed by a checksum over its own content and every file beside it.

A model folder holds `config.json` (kind, format_version, the model's config, the
normalisation, training summary, ...) and, for most kinds, `weights.safetensors`.
`write_config` is called last by a model's `save`: it records the sha256 of every
other file of the folder under "files" and then a sha256 over the whole config
(canonical JSON, every key but "checksum" itself) under "checksum". `read_config`
refuses, in one line naming the file, a config whose content (its normalisation
included) or any recorded file no longer matches, for every model kind alike.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from ddk.errors import ModelFileError

CONFIG = "config.json"  # the one file every model folder has: kind, format_version, config, normalisation, checksums
WEIGHTS = "weights.safetensors"  # the arrays, for the kinds that have any (float32/float64, no pickle)
CHECKSUM = "checksum"
FILES = "files"


def sha256_file(path: Path) -> str:
    """The sha256 (hex) of a file's bytes, read in 1 MiB blocks: the one file hash of ddk and the artifacts layer."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def content_checksum(desc: dict[str, Any]) -> str:
    """sha256 of the config's canonical JSON (sorted keys, no whitespace), without its "checksum" key."""
    body = {k: v for k, v in desc.items() if k != CHECKSUM}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def write_config(directory: str | Path, desc: dict[str, Any]) -> dict[str, Any]:
    """Write config.json last: the sha256 of every other file of `directory`, then the checksum over it all."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    files = {p.name: sha256_file(p) for p in sorted(directory.iterdir()) if p.is_file() and p.name != CONFIG}
    sealed = {**{k: v for k, v in desc.items() if k not in (CHECKSUM, FILES)}, FILES: files}
    sealed[CHECKSUM] = content_checksum(sealed)
    (directory / CONFIG).write_text(json.dumps(sealed, indent=2) + "\n")
    return sealed


def read_config(directory: str | Path) -> dict[str, Any]:
    """config.json of a model folder, checked against its own checksum and the files it records."""
    directory = Path(directory)
    path = directory / CONFIG
    if not path.is_file():
        raise ModelFileError(directory, f"no {CONFIG}, not a model directory")
    try:
        desc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelFileError(path, f"not valid JSON ({exc})") from None
    if not isinstance(desc, dict):
        raise ModelFileError(path, "not a model config (a JSON object expected)")
    if CHECKSUM not in desc:
        raise ModelFileError(path, "no checksum (written by an older version, or by hand): train or fit the model again")
    if content_checksum(desc) != desc[CHECKSUM]:
        raise ModelFileError(path, "content differs from its checksum (config or normalisation edited after the model was saved)")
    files = desc.get(FILES)
    if not isinstance(files, dict):
        raise ModelFileError(path, f"{FILES!r}: a mapping of file name to sha256 expected")
    for name, sha in files.items():
        f = directory / str(name)
        if not f.is_file():
            raise ModelFileError(f, f"missing (recorded in {CONFIG})")
        if sha256_file(f) != sha:
            raise ModelFileError(f, f"checksum differs from {CONFIG} (file modified or from another model)")
    return desc
