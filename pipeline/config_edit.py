"""Edit params.yaml in place, keeping its comments, key order and the sections nobody touched (ruamel.yaml)."""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from pipeline.errors import InputError


def _flow(value: Any, depth: int = 0) -> Any:
    """Plain lists and dicts a caller assigned -> ruamel nodes: sections in block style, what is inside them
    inline ({a: 1}, [a, b]), as params.yaml writes them."""
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    if isinstance(value, (CommentedMap, CommentedSeq)):
        for k in list(value.keys()) if isinstance(value, CommentedMap) else range(len(value)):
            value[k] = _flow(value[k], depth + 1)
        return value
    if isinstance(value, dict):
        m = CommentedMap()
        for k, v in value.items():
            m[k] = _flow(v, depth + 1)
        if depth >= 2:
            m.fa.set_flow_style()
        return m
    if isinstance(value, list):
        s = CommentedSeq([_flow(v, depth + 1) for v in value])
        s.fa.set_flow_style()
        return s
    return value


def update_params(path: str | Path, edit: Callable[[Any], None]) -> dict:
    """Load `path` (an empty mapping if missing), let `edit` change the mapping, write it back atomically.

    `edit` gets ruamel's mapping: assign keys of existing sections one by one (`set_keys`) to keep
    the comments beside them.

    Returns the new params as plain data.
    """
    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedMap
    from ruamel.yaml.error import YAMLError

    path = Path(path)
    rt = YAML()
    rt.preserve_quotes = True
    rt.width = 4096
    rt.representer.add_representer(type(None), lambda r, _: r.represent_scalar("tag:yaml.org,2002:null", "null"))
    try:
        data = rt.load(path.read_text()) if path.exists() else CommentedMap()
    except YAMLError as exc:
        raise InputError(path, f"not valid YAML ({str(exc).splitlines()[0]})") from None
    if data is None:
        data = CommentedMap()
    if not isinstance(data, CommentedMap):
        raise InputError(path, "params file must be a mapping of sections")
    edit(data)
    _flow(data)
    buf = io.StringIO()
    rt.dump(data, buf)
    text = buf.getvalue()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return yaml.safe_load(text) or {}


def set_keys(data: Any, section: str, values: dict) -> None:
    """data[section][k] = v for each item, creating the section if needed; the keys' comments stay."""
    sec = data.get(section)
    if sec is None:
        data[section] = dict(values)
        return
    for k, v in values.items():
        sec[k] = v
