"""The one error hierarchy of the pipeline, on top of ddk's base (`ddk.errors.DdkError`).

Library code raises these where bad input enters; only the CLI catches them and
turns them into a one-line message and a non-zero exit code.
"""

from __future__ import annotations

from ddk.errors import ConfigError, DdkError, FileProblem, ModelFileError


class PipelineError(DdkError):
    """Base of the pipeline's own errors (input files); `DdkError` is the base the CLI catches."""


class InputError(PipelineError, FileProblem):
    """A file the user gave is unreadable, malformed or inconsistent (`path: problem`, as ddk's FileProblem)."""


class ProfileError(InputError):
    """A vehicle profile is malformed or names signals the DBC lacks."""


class DbcError(InputError):
    """A DBC file does not parse."""


class LogFormatError(InputError):
    """A log file is truncated, corrupt or of an unknown format."""


__all__ = ["ConfigError", "DbcError", "DdkError", "InputError", "LogFormatError", "ModelFileError", "PipelineError", "ProfileError"]
