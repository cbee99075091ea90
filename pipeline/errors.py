"""The one error hierarchy of the pipeline.

Library code raises these where bad input enters; only the CLI catches them and
turns them into a one-line message and a non-zero exit code.
"""

from __future__ import annotations

from pathlib import Path


class PipelineError(Exception):
    """Base of every error the CLI reports as a one-line message."""

    exit_code: int = 2


class InputError(PipelineError):
    """A file the user gave is unreadable, malformed or inconsistent."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self):  # picklable across process pools despite the two-argument constructor
        return (type(self), (self.path, self.problem))


class ConfigError(PipelineError):
    """A parameter in params.yaml (or on the command line) is missing or out of range."""


class ProfileError(InputError):
    """A vehicle profile is malformed or names signals the DBC lacks."""


class DbcError(InputError):
    """A DBC file does not parse."""


class LogFormatError(InputError):
    """A log file is truncated, corrupt or of an unknown format."""


class ModelFileError(InputError):
    """A model directory is missing, tampered with, or of another version/shape."""
