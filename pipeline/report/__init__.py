"""The report a person reads: Markdown with the findings, RMSE tables, plots, data quality and provenance.

markdown (cells, tables), findings (the automatic reading), envelope (the training envelope
and its finding), models (eigenvalues, the Models table), sections (ingest, replay, tracking, provenance), stage (run_report).
"""

from pipeline.report.findings import automatic_reading
from pipeline.report.markdown import fmt_modulus
from pipeline.report.sections import track_section
from pipeline.report.stage import run_report

__all__ = ["automatic_reading", "fmt_modulus", "run_report", "track_section"]
