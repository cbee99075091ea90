"""The ingest stage's output: one Parquet per log on the 20 ms grid, and report.json.

Folder (docs/contracts.md): `<log_stem>.parquet` per log (columns t, segment,
the six states, steer, pedal|accel; schema metadata `ddk` =
{"log", "profile", "longitudinal"}), `report.json`, `manifest.json`.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.artifacts.folder import PARQUET_ROW_GROUP, FolderWriter, StageFolder, parquet_metadata, parquet_options, rerun, write_parquet, written
from pipeline.artifacts.results import Record, validate
from pipeline.channels import LONGITUDINAL, STATE, STEER
from pipeline.errors import InputError

STAGE = "ingest"
REPORT = "report.json"


class LogRecord(Record):
    """One log of report.json (`pipeline.ingest.stage.LogReport`)."""

    log: str
    frames_read: int = 0
    frames_decoded: int = 0
    rejected: dict[str, int] = {}
    lines_skipped: int = 0
    bad_values: dict[str, int] = {}
    empty_values: dict[str, int] = {}
    truncated: bool = False
    gaps: int = 0
    segments: int = 0
    rows: int = 0
    coverage: dict[str, float] = {}
    error: str | None = None


class IngestTotals(Record):
    logs: int
    logs_failed: int = 0
    frames_read: int = 0
    frames_decoded: int = 0
    rejected: dict[str, int] = {}
    lines_skipped: int = 0
    truncated_logs: int = 0
    gaps: int = 0
    segments: int = 0
    rows: int = 0
    coverage: dict[str, float] = {}


class IngestReport(Record):
    total: IngestTotals
    logs: list[LogRecord]


def writer(out_dir: str | Path) -> FolderWriter:
    """The ingest output folder's writer: logs are written into its `path` (by worker processes too)."""
    return FolderWriter(out_dir, STAGE)


def write_report(w: FolderWriter, report: Mapping[str, Any]) -> Path:
    """report.json, written after the logs: refused unless it reads back as an `IngestReport`."""
    validate(IngestReport, report, w.path / REPORT)
    return w.write_text(REPORT, json.dumps(report, indent=2))


def write_log(frame: pd.DataFrame, metadata: Mapping[str, Any], path: Path) -> None:
    """One ingested log as Parquet with page checksums (called inside the writer's temporary folder)."""
    write_parquet(pa.Table.from_pandas(frame, preserve_index=False), Path(path), metadata)


class LogWriter:
    """One ingested log written as its rows come (`write`, columns in a fixed order), so that a drive's rows are
    never all in memory: each full row group of PARQUET_ROW_GROUP rows goes to the file when it is complete, the
    groups `write_log` cuts one table into, so the file is the same byte for byte; a log of less than one group
    is `write_log` of its rows. `with LogWriter(...) as w:` removes the file when the block raises (a drive that
    fails leaves nothing in the stage folder)."""

    def __init__(self, path: str | Path, metadata: Mapping[str, Any]) -> None:
        self.path, self.metadata = Path(path), dict(metadata)
        self.rows = 0
        self._buffer: list[Mapping[str, np.ndarray]] = []
        self._buffered = 0
        self._writer: pq.ParquetWriter | None = None

    def write(self, columns: Mapping[str, np.ndarray]) -> None:
        n = len(next(iter(columns.values()))) if columns else 0
        if not n and self._buffer:  # (the first part is kept even empty: a log of no rows still has typed columns)
            return
        self._buffer.append(columns)
        self._buffered += n
        self.rows += n
        if self._buffered >= PARQUET_ROW_GROUP:
            whole = self._take()
            cut = (self._buffered // PARQUET_ROW_GROUP) * PARQUET_ROW_GROUP
            self._write_groups({c: v[:cut] for c, v in whole.items()})
            rest = {c: v[cut:] for c, v in whole.items()}
            self._buffer, self._buffered = ([rest] if cut < len(next(iter(whole.values()))) else []), self._buffered - cut

    def close(self) -> None:
        whole = self._take()
        if self._writer is None:  # less than a row group in all: one table, as write_log writes it
            self.path.parent.mkdir(parents=True, exist_ok=True)
            write_parquet(_pandas_table(whole), self.path, self.metadata)
            return
        with written(self.path):
            if whole and len(next(iter(whole.values()))):
                self._writer.write_table(self._table(whole), row_group_size=PARQUET_ROW_GROUP)
            self._writer.close()
        self._writer = None

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
            return
        if self._writer is not None:
            self._writer.close()
        self.path.unlink(missing_ok=True)

    def _take(self) -> dict[str, np.ndarray]:
        if not self._buffer:
            return {}
        names = list(self._buffer[0])
        return {c: np.concatenate([b[c] for b in self._buffer]) if len(self._buffer) > 1 else self._buffer[0][c] for c in names}

    def _table(self, columns: Mapping[str, np.ndarray]) -> pa.Table:
        table = _pandas_table(columns)
        return table.replace_schema_metadata({**(table.schema.metadata or {}), b"ddk": json.dumps(self.metadata).encode()})

    def _write_groups(self, columns: Mapping[str, np.ndarray]) -> None:
        table = self._table(columns)
        with written(self.path):
            if self._writer is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._writer = pq.ParquetWriter(self.path, table.schema, **parquet_options(table.schema))
            self._writer.write_table(table, row_group_size=PARQUET_ROW_GROUP)


def _pandas_table(columns: Mapping[str, np.ndarray]) -> pa.Table:
    """`pa.Table.from_pandas(pd.DataFrame(columns), preserve_index=False)`, schema and its pandas metadata included,
    without building the DataFrame (a third of writing a drive's rows): numeric columns, whose schema does not
    depend on the rows."""
    schema = _pandas_schema(tuple((c, v.dtype.str) for c, v in columns.items()))
    return pa.Table.from_arrays([pa.array(np.ascontiguousarray(v)) for v in columns.values()], schema=schema)


@functools.lru_cache(maxsize=16)
def _pandas_schema(columns: tuple[tuple[str, str], ...]) -> pa.Schema:
    return pa.Table.from_pandas(pd.DataFrame({c: np.zeros(0, np.dtype(d)) for c, d in columns}), preserve_index=False).schema


def read_log_file(path: str | Path) -> pd.DataFrame:
    """One log `ingest_log` wrote on its own (outside a stage folder, e.g. `ddk profile check`'s scratch run),
    read with its Parquet page checksums verified."""
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path, page_checksum_verification=True).to_pandas()
    except (pa.ArrowException, OSError) as exc:
        raise InputError(path, f"not a readable Parquet file ({str(exc).splitlines()[0]})") from None


class IngestedFolder:
    """A sealed ingest folder: its logs (only those its manifest lists) and report."""

    def __init__(self, path: str | Path) -> None:
        self.folder = StageFolder(path, STAGE)
        self.path = self.folder.path

    @property
    def logs(self) -> list[str]:
        """Stems of the ingested logs, sorted."""
        return [n[: -len(".parquet")] for n in self.folder.names(".parquet")]

    def read_log(self, stem: str) -> tuple[pd.DataFrame, str]:
        """One log's rows (t, segment, STATE, steer, pedal|accel) and its longitudinal control name."""
        name = f"{stem}.parquet"
        path = self.path / name
        table = self.folder.read_parquet(name)
        names = set(table.column_names)
        lon = [c for c in LONGITUDINAL if c in names]
        if len(lon) != 1:
            raise InputError(path, f"needs exactly one longitudinal control column of {LONGITUDINAL}, found {lon or 'none'}; {rerun(STAGE)}")
        need = ["t", "segment", *STATE, STEER, lon[0]]
        missing = [c for c in need if c not in names]
        if missing:
            raise InputError(path, f"missing column(s) {', '.join(missing)}; {rerun(STAGE)}")
        declared = parquet_metadata(table, path).get("longitudinal", lon[0])
        if declared != lon[0]:
            raise InputError(path, f"metadata says longitudinal {declared!r} but the column is {lon[0]!r}")
        frame = table.select(need).to_pandas()
        for c in need:
            if not pd.api.types.is_numeric_dtype(frame[c]):
                raise InputError(path, f"column {c!r} is not numeric ({frame[c].dtype})")
        return frame, lon[0]

    @cached_property
    def report(self) -> IngestReport:
        return validate(IngestReport, self.folder.read_json(REPORT), self.path / REPORT)
