"""The errors ddk/ raises on bad input: one base the CLI catches, turned into one line and exit code 2.

`pipeline.errors` builds on this base (ddk never imports pipeline), so one `except DdkError`
covers every error either package raises on a bad config, model file or input file.
"""

from __future__ import annotations

from pathlib import Path


class DdkError(Exception):
    """Base of every error reported to the user as a one-line message (never a traceback)."""

    exit_code: int = 2


class ConfigError(DdkError, ValueError):
    """A parameter (params.yaml, the command line, a model's config) is missing, of the wrong type or out of range."""


class FileProblem(DdkError):
    """Base of the errors about one file: `path: problem`, with both kept (path, problem) and picklable."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self) -> tuple[type, tuple[str, str]]:  # picklable across process pools
        return (type(self), (self.path, self.problem))


class ModelFileError(FileProblem):
    """A model directory is missing, tampered with, or of another version, kind or shape."""
