"""TOML parameter files for dataclasses of dataclass sections (one ``[section]`` per field).

Shared by every method's parameters (OT-RBM, BY-RBM, ST-RBM): unknown sections or
keys and wrong types raise :class:`~otrbm.errors.ParameterError` naming them; ints
are accepted where floats are expected. Range checks stay with each dataclass.
"""

from __future__ import annotations

import tomllib
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from .errors import ParameterError


def sections_from_dict(data: dict[str, Any], base: Any, hint: str) -> Any:
    """Replace values of the dataclass-of-dataclasses ``base`` from a nested dict (TOML layout).

    ``hint`` (e.g. "see `otrbm params --dump`") ends the unknown-section message.
    """
    known = {f.name for f in fields(base)}
    updates = {}
    for section, values in data.items():
        if section not in known:
            raise ParameterError(
                f"unknown parameter section [{section}]. Fix: use one of {', '.join(sorted(known))} ({hint})"
            )
        if not isinstance(values, dict):
            raise ParameterError(f"[{section}] must be a table of values, got {values!r}")
        current = getattr(base, section)
        sub = {f.name for f in fields(current)}
        converted = {}
        for key, v in values.items():
            if key not in sub:
                raise ParameterError(f"unknown parameter {section}.{key}. Fix: use one of {', '.join(sorted(sub))}")
            expected = type(getattr(current, key))
            if expected is float and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)
            if not isinstance(v, expected):
                raise ParameterError(
                    f"parameter {section}.{key} = {v!r} has the wrong type. Fix: give a {expected.__name__}"
                )
            converted[key] = v
        updates[section] = replace(current, **converted)
    return replace(base, **updates)


def read_toml(path: str | Path, hint: str) -> dict[str, Any]:
    """Parsed TOML file; a missing or invalid file raises :class:`ParameterError` (``hint``: how to write one)."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"parameter file {path} does not exist. Fix: write one with {hint}")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"parameter file {path} is not valid TOML: {exc}") from None


def toml_value(v: Any) -> str:
    """A Python scalar as a TOML value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v) if isinstance(v, float) else str(v)
