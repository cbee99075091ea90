"""A stage's output folder: written whole into a temporary folder, sealed by a manifest, renamed into place.

Writing (`FolderWriter`, a context manager):

- takes a lock beside the output (`.<name>.lock`, filelock), so a second run into
  the same folder fails at once with one line instead of mixing its files in;
- the stage writes into a fresh temporary folder beside the output
  (`.<name>.tmp-*`), so the output holds only this run's files;
- on a clean exit `manifest.json` is written last, listing every file with its
  sha256, size and (Parquet, CSV) row count, and the folder is renamed over the
  old output (sealed outputs of other stages nested in it, such as
  results/evaluate/replay, are moved into the new one); on an exception the
  temporary folder is removed and the old output stays as it was. A killed writer leaves only a temporary folder, which no
  consumer reads and the next writer removes.

Reading (`StageFolder`): a folder without a manifest is refused with one line
naming the stage to rerun; only files the manifest lists are read, each checked
against its sha256 (and Parquet against its page checksums) before it is used.
"""

from __future__ import annotations

import csv
import errno
import hashlib
import io
import json
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
from filelock import FileLock, Timeout

from ddk.modelfile import sha256_file
from pipeline.errors import InputError

MANIFEST = "manifest.json"
FORMAT_VERSION = 1
# Files a version-control tool keeps in an output folder (DVC writes .gitignore where no parent
# ignores the outputs): carried over into the new folder, never listed or read.
VCS_FILES = (".gitignore",)
# How to rerun each stage, for the one-line errors.
COMMANDS: dict[str, str] = {
    "synth": "ddk synth",
    "ingest": "ddk ingest",
    "episodes": "ddk episodes",
    "train": "ddk train",
    "baseline": "ddk baseline",
    "model": "ddk train or ddk baseline",
    "evaluate": "ddk evaluate",
    "replay": "ddk replay",
    "track": "ddk track",
    "report": "ddk report",
}
PARQUET_ROW_GROUP = 65536
# errno values only a write gives: an OSError with one of them and no file name is a failed write into the output
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})


def rerun(stage: str) -> str:
    return f"rerun the {stage} stage ({COMMANDS.get(stage, 'ddk ' + stage)})"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# ---------------------------------------------------------------- the manifest


@dataclass(frozen=True)
class FileEntry:
    sha256: str
    bytes: int
    rows: int | None = None  # Parquet rows, CSV data rows; None for other files

    def to_dict(self) -> dict[str, Any]:
        return {"sha256": self.sha256, "bytes": self.bytes, "rows": self.rows}


@dataclass(frozen=True)
class Manifest:
    """What a stage wrote: every file (relative POSIX path) with its sha256, size and row count."""

    stage: str
    files: Mapping[str, FileEntry]
    format_version: int = FORMAT_VERSION

    def to_json(self) -> str:
        body = {"stage": self.stage, "format_version": self.format_version, "files": {k: self.files[k].to_dict() for k in sorted(self.files)}}
        return json.dumps(body, indent=1) + "\n"

    @classmethod
    def parse(cls, text: str, where: Path) -> Manifest:
        try:
            d = json.loads(text)
            files = {
                str(k): FileEntry(str(v["sha256"]), int(v["bytes"]), None if v.get("rows") is None else int(v["rows"])) for k, v in d["files"].items()
            }
            return cls(stage=str(d["stage"]), files=files, format_version=int(d["format_version"]))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputError(where, f"not a stage manifest ({type(exc).__name__}: {exc})") from None


def _rows(path: Path) -> int | None:
    if path.suffix == ".parquet":
        try:
            return int(pq.read_metadata(path).num_rows)
        except (pa.ArrowException, OSError):
            return None  # not Parquet after all: its readers refuse it
    if path.suffix == ".csv":
        with open(path, newline="") as f:
            return max(sum(1 for _ in csv.reader(f)) - 1, 0)
    return None


def build_manifest(folder: Path, stage: str) -> Manifest:
    files = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_file() and rel != MANIFEST and rel not in VCS_FILES:
            files[rel] = FileEntry(sha256_file(p), p.stat().st_size, _rows(p))
    return Manifest(stage, files)


# ---------------------------------------------------------------- writing


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def nested_outputs(folder: Path, stage: str) -> list[Path]:
    """Sealed outputs of other stages inside `folder` (e.g. results/evaluate/replay): they are not this stage's
    files, so a rewrite of `folder` keeps them."""
    out = []
    for child in sorted(folder.iterdir()):
        m = child / MANIFEST
        if child.is_dir() and not child.name.startswith(".") and m.is_file():
            try:
                other = json.loads(m.read_text()).get("stage")
            except (OSError, json.JSONDecodeError, AttributeError):
                continue
            if other != stage:
                out.append(child)
    return out


def lock_path(out: Path) -> Path:
    return out.parent / f".{out.name}.lock"


class FolderWriter:
    """`with FolderWriter(out, "episodes") as w:` write into `w.path`; sealed and renamed into place on a clean exit."""

    def __init__(self, out: str | Path, stage: str) -> None:
        self.out = Path(out)
        self.stage = stage
        self.path = self.out  # the temporary folder once entered
        self.manifest: Manifest | None = None
        self._lock: FileLock | None = None

    def __enter__(self) -> FolderWriter:
        out = self.out
        if out.exists() and not out.is_dir():
            raise InputError(out, "exists and is not a folder (the output must be a folder)")
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise InputError(out.parent, "is not a folder, so the output cannot go under it") from None
        except OSError as exc:
            raise InputError(out.parent, f"cannot create the output's folder ({exc.strerror or exc})") from None
        lock = lock_path(out)
        # Created here, not by filelock: filelock reports a lock file it cannot create (a read-only or
        # virtual folder such as /proc) as a lock held by someone else, which sends the user looking for a run.
        try:
            os.close(os.open(lock, os.O_RDWR | os.O_CREAT, 0o644))
        except OSError as exc:
            raise InputError(lock, f"cannot create the output's lock file ({exc.strerror or exc})") from None
        self._lock = FileLock(lock, timeout=0)
        try:
            self._lock.acquire()
        except Timeout:
            raise InputError(out, f"another {self.stage} run is writing this folder (lock {lock}); wait for it to finish") from None
        except OSError as exc:
            raise InputError(lock, f"cannot lock the output ({exc.strerror or exc})") from None
        try:
            # Leftovers of killed writers (no live writer owns them: we hold the lock).
            for old in out.parent.glob(f".{out.name}.tmp-*"):
                shutil.rmtree(old, ignore_errors=True)
            for old in out.parent.glob(f".{out.name}.old-*"):
                shutil.rmtree(old, ignore_errors=True)
            self.path = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
        except OSError as exc:
            self._release()
            raise InputError(out.parent, f"cannot write here ({exc.strerror or exc})") from None
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        try:
            if exc_type is None:
                self._commit()
            else:
                shutil.rmtree(self.path, ignore_errors=True)
        finally:
            self._release()
        if isinstance(exc, OSError) and exc.filename is None and exc.errno in WRITE_ERRNOS:
            # a writer that names no file (pyarrow, a plain write()): the output folder is the culprit the user can act on
            raise InputError(self.out, f"cannot write the output ({exc.strerror or exc})") from None

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _commit(self) -> None:
        try:
            manifest = build_manifest(self.path, self.stage)
            with open(self.path / MANIFEST, "w") as f:
                f.write(manifest.to_json())
                f.flush()
                os.fsync(f.fileno())
            for name in VCS_FILES:
                if (self.out / name).is_file():
                    shutil.copy2(self.out / name, self.path / name)
            _fsync_dir(self.path)
            old = None
            if self.out.exists():
                old = self.out.parent / f".{self.out.name}.old-{os.getpid()}"
                os.rename(self.out, old)
            os.rename(self.path, self.out)
            if old is not None:
                for child in nested_outputs(old, self.stage):
                    if not (self.out / child.name).exists():
                        os.rename(child, self.out / child.name)
            _fsync_dir(self.out.parent)
        except OSError as exc:
            shutil.rmtree(self.path, ignore_errors=True)
            raise InputError(self.out, f"cannot write the output ({exc.strerror or exc})") from None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        self.manifest = manifest

    # helpers for the stage's files (any other file the stage writes under `path` is listed too)

    def file(self, rel: str) -> Path:
        p = self.path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write_text(self, rel: str, text: str) -> Path:
        p = self.file(rel)
        with written(p):
            p.write_text(text)
        return p

    def write_json(self, rel: str, obj: Any, indent: int | None = 2, newline: bool = True) -> Path:
        return self.write_text(rel, json.dumps(obj, indent=indent) + ("\n" if newline else ""))

    def write_parquet(self, rel: str, table: pa.Table, metadata: Mapping[str, Any] | None = None) -> Path:
        p = self.file(rel)
        write_parquet(table, p, metadata)
        return p


def parquet_options(schema: pa.Schema) -> dict[str, Any]:
    """The writer options of every stage's Parquet: page checksums, and dictionary encoding only where it pays.

    A column of measured floats has about as many distinct values as rows, so pyarrow's default dictionary (kept
    while it stays under 1 MB: the whole of a drive's column) makes the file bigger and the write 4x slower
    (measured on an ingested drive of 12,897 rows: 8.0 ms and 1.07 MB with it, 1.9 ms and 0.88 MB without). The
    values read back are the same either way; integer columns (segment ids, few values) keep it."""
    flat = not any(pa.types.is_nested(f.type) for f in schema)
    keep = [f.name for f in schema if not pa.types.is_floating(f.type)] if flat else True
    return {"write_page_checksum": True, "use_dictionary": keep}


def write_parquet(table: pa.Table, path: Path, metadata: Mapping[str, Any] | None = None) -> None:
    """Parquet with page checksums; `metadata` goes under the schema metadata key `ddk` as JSON."""
    if metadata is not None:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"ddk": json.dumps(dict(metadata)).encode()})
    with written(path):
        pq.write_table(table, path, row_group_size=PARQUET_ROW_GROUP, **parquet_options(table.schema))


@contextmanager
def written(path: Path) -> Iterator[None]:
    """An OSError while writing `path` (a full disk, a file-size limit) as a one-line error naming `path`:
    write() and pyarrow raise it without a file name (`[Errno 28] No space left on device`)."""
    try:
        yield
    except OSError as exc:
        raise InputError(path, f"cannot write ({_reason(exc)})") from None


def _reason(exc: OSError) -> str:
    if exc.errno is not None and exc.strerror and "Detail:" not in exc.strerror:
        return exc.strerror
    text = str(exc)
    # pyarrow: "[Errno 28] Error writing bytes to file. Detail: [errno 28] No space left on device"
    return text.rsplit("Detail:", 1)[-1].split("]", 1)[-1].strip() if "Detail:" in text else text


class AtomicFile:
    """`with AtomicFile(path) as tmp:` write `tmp`; renamed over `path` on a clean exit (single-file outputs)."""

    def __init__(self, path: str | Path) -> None:
        self.target = Path(path)
        self.path = self.target

    def __enter__(self) -> Path:
        if self.target.is_dir():
            raise InputError(self.target, "is a folder, not a file")
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f".{self.target.name}.tmp-", dir=self.target.parent)
        except (FileExistsError, NotADirectoryError):
            raise InputError(self.target.parent, "is not a folder, so the output cannot go under it") from None
        except OSError as exc:
            raise InputError(self.target, f"cannot write ({exc.strerror or exc})") from None
        os.close(fd)
        self.path = Path(name)
        return self.path

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if exc_type is not None:
            self.path.unlink(missing_ok=True)
            return
        try:
            os.replace(self.path, self.target)
        except OSError as exc:
            self.path.unlink(missing_ok=True)
            raise InputError(self.target, f"cannot write ({exc.strerror or exc})") from None


# ---------------------------------------------------------------- reading


class StageFolder:
    """A sealed stage output: its manifest, and its listed files read with their checksums verified."""

    def __init__(self, path: str | Path, stage: str) -> None:
        self.path = Path(path)
        self.stage = stage
        if not self.path.is_dir():
            what = "is not a folder" if self.path.exists() else "not found"
            raise InputError(self.path, f"{what}; {rerun(stage)}")
        mpath = self.path / MANIFEST
        try:
            text = mpath.read_text()
        except FileNotFoundError:
            raise InputError(
                self.path, f"no {MANIFEST}: not a complete {stage} output (interrupted, or written by an older version); {rerun(stage)}"
            ) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(mpath, f"unreadable ({exc}); {rerun(stage)}") from None
        self.manifest = Manifest.parse(text, mpath)
        if self.manifest.format_version != FORMAT_VERSION:
            raise InputError(mpath, f"manifest format_version {self.manifest.format_version}, this code reads {FORMAT_VERSION}; {rerun(stage)}")
        wrote = self.manifest.stage
        if wrote != stage and not (stage == "model" and wrote in ("train", "baseline")):
            raise InputError(self.path, f"written by the {wrote} stage, not {stage}; pass the {stage} stage's output folder")

    def names(self, suffix: str = "", under: str = "") -> list[str]:
        """Listed files (sorted), optionally those ending in `suffix` directly inside folder `under`."""
        out = []
        for n in sorted(self.manifest.files):
            parent, _, base = n.rpartition("/")
            if parent == under.strip("/") and base.endswith(suffix):
                out.append(n)
        return out

    def has(self, name: str) -> bool:
        return name in self.manifest.files

    def entry(self, name: str) -> FileEntry:
        try:
            return self.manifest.files[name]
        except KeyError:
            raise InputError(self.path / name, f"not listed in {MANIFEST} of this {self.stage} output; {rerun(self.stage)}") from None

    def read_bytes(self, name: str) -> bytes:
        """A listed file's bytes, refused unless its size and sha256 match the manifest."""
        entry = self.entry(name)
        path = self.path / name
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise InputError(path, f"listed in {MANIFEST} but missing; {rerun(self.stage)}") from None
        except OSError as exc:
            raise InputError(path, f"unreadable ({exc.strerror or exc})") from None
        if len(data) != entry.bytes or sha256_bytes(data) != entry.sha256:
            raise InputError(
                path,
                f"content differs from its sha256 in {MANIFEST} (corrupted or edited after the {self.stage} stage wrote it); {rerun(self.stage)}",
            )
        return data

    def verified_path(self, name: str) -> Path:
        """The path of a listed file after checking it (for readers that need a path, e.g. copying a PNG)."""
        self.read_bytes(name)
        return self.path / name

    def read_text(self, name: str) -> str:
        try:
            return self.read_bytes(name).decode()
        except UnicodeDecodeError:
            raise InputError(self.path / name, "not UTF-8 text") from None

    def read_json(self, name: str) -> Any:
        try:
            return json.loads(self.read_text(name))
        except json.JSONDecodeError as exc:
            raise InputError(self.path / name, f"not valid JSON ({exc.msg}, line {exc.lineno})") from None

    def read_parquet(self, name: str, columns: list[str] | None = None) -> pa.Table:
        """A listed Parquet file: sha256 checked, then read with page checksum verification."""
        data = self.read_bytes(name)
        path = self.path / name
        try:
            table = pq.read_table(pa.BufferReader(data), columns=columns, page_checksum_verification=True)
        except (pa.ArrowException, OSError) as exc:
            raise InputError(path, f"not a readable Parquet file ({str(exc).splitlines()[0]})") from None
        table = without_pandas_metadata(table)
        rows = self.entry(name).rows
        if rows is not None and table.num_rows != rows:
            raise InputError(path, f"{table.num_rows} rows, {MANIFEST} lists {rows}; {rerun(self.stage)}")
        return table

    def csv_rows(self, name: str) -> Iterator[list[str]]:
        return csv.reader(io.StringIO(self.read_text(name), newline=""))


def without_pandas_metadata(table: pa.Table) -> pa.Table:
    """The table without pandas' schema metadata: stage outputs hold plain columns (no index), so `to_pandas` needs
    none, and pandas follows that JSON blindly (a damaged footer there is a KeyError, or a silently renamed column)."""
    meta = table.schema.metadata or {}
    return table.replace_schema_metadata({k: v for k, v in meta.items() if k != b"pandas"}) if b"pandas" in meta else table


def parquet_metadata(table: pa.Table, path: Path) -> dict[str, Any]:
    """The JSON object under the schema metadata key `ddk` ({} when absent)."""
    raw = (table.schema.metadata or {}).get(b"ddk")
    if raw is None:
        return {}
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError:
        raise InputError(path, "Parquet metadata 'ddk' is not a JSON object") from None
    if not isinstance(meta, dict):
        raise InputError(path, "Parquet metadata 'ddk' is not a JSON object")
    return meta
