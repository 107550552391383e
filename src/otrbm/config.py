"""Parameter files: one TOML reader, one section convention, one dumper, shared range checks.

Every otrbm parameter file is TOML with one ``[section]`` per group of settings
(``otrbm params --dump --method otrbm|bayer|streeter|ep``, ``otrbm generate
--print-params``). In Python the parameters are frozen dataclasses with the
paper's (or the model's) values as defaults:

* the fibre methods are dataclasses of dataclass sections (``FiberParams().lv.alpha_endo``),
  read with :func:`sections_from_dict`;
* flat dataclasses (``EPParams``, ``HeartParams``) name each field's section in the
  field metadata (``field(metadata={"section": "ionic"})``), read with :func:`flat_from_dict`.

Unknown sections or keys, wrong types, unreadable or non-UTF-8 files raise the
caller's error type (default :class:`~otrbm.errors.ParameterError`) naming them and
the fix; ints are accepted where floats are expected. Range checks stay with each
dataclass (``__post_init__``) and use :func:`check_range` / :func:`check_choice`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from .errors import OtrbmError, ParameterError

#: longest value echoed back in an error message (longer ones are cut)
ECHO_LIMIT = 80


def echo(value: Any) -> str:
    """``repr(value)`` cut to :data:`ECHO_LIMIT` characters for messages."""
    text = repr(value)
    return text if len(text) <= ECHO_LIMIT else text[: ECHO_LIMIT - 5] + " ...)"


def read_toml(
    path: str | Path, what: str = "parameter file", hint: str = "", error: type[OtrbmError] = ParameterError
) -> dict[str, Any]:
    """The parsed TOML file at ``path``; any problem raises ``error`` naming ``what`` and the fix (``hint``)."""
    path = Path(path)
    fix = f" Fix: write one with {hint}" if hint else " Fix: check the path"
    if path.is_dir():
        raise error(f"{what} {path} is a directory, not a file.{fix}")
    if not path.is_file():
        raise error(f"{what} {path} does not exist.{fix}")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise error(f"{what} {path} cannot be read ({exc.strerror or exc}). Fix: check its permissions") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path} is not UTF-8 text (byte {exc.start}). Fix: save it as UTF-8 TOML") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} {path} is not valid TOML: {exc}") from None


def checked_value(name: str, value: Any, expected: type, error: type[OtrbmError]) -> Any:
    """``value`` checked against the type of the default (float accepts int; optional floats accept numbers)."""
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if expected is type(None) and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if expected is tuple and isinstance(value, list):
        return tuple(value)
    if not isinstance(value, expected) or (expected is not bool and isinstance(value, bool)):
        names = {int: "a whole number", bool: "true or false", str: "a quoted string", tuple: "a list"}
        want = "a number" if expected in (float, type(None)) else names.get(expected, f"a {expected.__name__}")
        raise error(f"parameter {name} = {echo(value)} has the wrong type. Fix: give {want}")
    return value


def sections_from_dict(data: dict[str, Any], base: Any, hint: str, error: type[OtrbmError] = ParameterError) -> Any:
    """Replace values of the dataclass-of-dataclasses ``base`` from a nested dict (TOML layout).

    ``hint`` (e.g. "see `otrbm params --dump`") ends the unknown-section message.
    """
    known = {f.name for f in fields(base)}
    updates = {}
    for section, values in data.items():
        if section not in known:
            raise error(f"unknown parameter section [{echo(section)[1:-1]}]. Fix: use one of "
                        f"{', '.join(sorted(known))} ({hint})")
        if not isinstance(values, dict):
            raise error(f"[{section}] must be a table of values, got {echo(values)}")
        current = getattr(base, section)
        sub = {f.name for f in fields(current)}
        converted = {}
        for key, v in values.items():
            if key not in sub:
                raise error(f"unknown parameter {section}.{echo(key)[1:-1]}. Fix: use one of {', '.join(sorted(sub))}")
            converted[key] = checked_value(f"{section}.{key}", v, type(getattr(current, key)), error)
        updates[section] = replace(current, **converted)
    return replace(base, **updates)


def section_of(f) -> str:
    """The TOML section of a field of a flat parameter dataclass."""
    return f.metadata.get("section", "")


def _field_type(f) -> type:
    if f.default is not MISSING and f.default is not None:
        return type(f.default)
    if f.default_factory is not MISSING:
        return type(f.default_factory())
    return type(None)  # an optional number (default None)


def flat_from_dict(
    data: dict[str, Any], base: Any, hint: str, error: type[OtrbmError] = ParameterError, flat_ok: bool = True,
    what: str = "parameter",
) -> dict[str, Any]:
    """Changes for the flat dataclass ``base`` from a sectioned dict (``[section] key = v``).

    Returns ``{field: value}`` (apply with the dataclass's own copy method). With
    ``flat_ok`` top-level ``key = v`` entries are accepted too (files written before
    sections existed).
    """
    by_name = {f.name: f for f in fields(base)}
    sections = {section_of(f) for f in by_name.values()}
    changes: dict[str, Any] = {}

    def take(key: str, value: Any, section: str | None) -> None:
        f = by_name.get(key)
        if f is None or (section is not None and section_of(f) != section):
            where = f"[{section}]" if section else "at the top level"
            names = [n for n, g in by_name.items() if section is None or section_of(g) == section]
            raise error(f"unknown {what} {echo(key)} {where}. Fix: use one of {', '.join(names)} ({hint})")
        changes[key] = checked_value(f"{section + '.' if section else ''}{key}", value, _field_type(f), error)

    for key, value in data.items():
        if isinstance(value, dict):
            if key not in sections:
                raise error(f"unknown parameter section [{echo(key)[1:-1]}]. Fix: use one of "
                            f"{', '.join(sorted(s for s in sections if s))} ({hint})")
            for k, v in value.items():
                take(k, v, key)
        elif flat_ok:
            take(key, value, None)
        else:
            raise error(f"parameter {echo(key)[1:-1]} must be inside a [section] ({hint})")
    return changes


def toml_value(v: Any) -> str:
    """A Python scalar (or a tuple/list of them) as a TOML value."""
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v) if isinstance(v, float) else str(v)


def dump_sections(p: Any, header: list[str], comments: dict[str, str]) -> str:
    """A commented TOML document of a dataclass of dataclass sections.

    ``comments`` maps ``"section"`` and ``"section.key"`` (or just ``"key"``) to text.
    """
    lines = [f"# {h}".rstrip() for h in header] + [""]
    for f in fields(p):
        section = getattr(p, f.name)
        if not is_dataclass(section):
            continue
        if comments.get(f.name):
            lines.append(f"# {comments[f.name]}")
        lines.append(f"[{f.name}]")
        for sf in fields(section):
            c = comments.get(f"{f.name}.{sf.name}", comments.get(sf.name, ""))
            lines.append(f"{sf.name} = {toml_value(getattr(section, sf.name))}" + (f"  # {c}" if c else ""))
        lines.append("")
    return "\n".join(lines)


def dump_flat(p: Any, header: list[str], comments: dict[str, str], section_comments: dict[str, str],
              derived: set[str] = frozenset()) -> str:
    """A commented, sectioned TOML document of a flat parameter dataclass.

    Fields named in ``derived`` (values that follow from others unless set) are written as comments.
    """
    lines = [f"# {h}".rstrip() for h in header] + [""]
    done: list[str] = []
    for f in fields(p):
        s = section_of(f)
        if s in done:
            continue
        done.append(s)
        if section_comments.get(s):
            lines.append(f"# {section_comments[s]}")
        lines.append(f"[{s}]")
        for g in fields(p):
            if section_of(g) != s:
                continue
            v = getattr(p, g.name)
            c = comments.get(g.name, "")
            entry = f"{g.name} = {toml_value(v)}"
            if g.name in derived or v is None:
                entry = f"# {entry} (derived unless set)" if v is not None else f"# {g.name} = (derived)"
            lines.append(entry + (f"  # {c}" if c else ""))
        lines.append("")
    return "\n".join(lines)


def attribute_docs(cls: type) -> dict[str, str]:
    """``{field: text}`` from the attribute docstrings (a string right after each field) of a dataclass."""
    import ast
    import inspect

    try:
        body = ast.parse(inspect.getsource(cls)).body[0].body
    except (OSError, TypeError, SyntaxError):  # pragma: no cover - frozen install without sources
        return {}
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def check_range(name: str, value: float, lo: float, hi: float, unit: str = "", closed: bool = True) -> None:
    """Raise :class:`ParameterError` unless ``lo <= value <= hi`` (``lo < value < hi`` when not ``closed``)."""
    ok = math.isfinite(value) and (lo <= value <= hi if closed else lo < value < hi)
    if not ok:
        bounds = f"[{lo:g}, {hi:g}]" if closed else f"({lo:g}, {hi:g})"
        raise ParameterError(f"{name} = {echo(value)} is out of range. Fix: use {unit + ' ' if unit else 'a value '}"
                             f"in {bounds}")


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    """Raise :class:`ParameterError` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ParameterError(f"{name} = {echo(value)} is not allowed. Fix: use one of {', '.join(choices)}")
