"""Typed, validated configuration fields: the machinery behind :mod:`icemap.config`.

Each parameter is a dataclass field made by :func:`num`, :func:`choice`, :func:`text`,
:func:`texts` or :func:`flag`, whose metadata holds its range or choices, where its default
comes from and what it means; a :class:`Section` checks every field on construction and knows
its TOML table. :func:`load_toml`, :func:`sections_toml` and :func:`sections_markdown` read and
write any configuration made of sections (the analysis's and the simulator's).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, KeysView, Mapping
from dataclasses import field, fields
from pathlib import Path
from typing import Any

from icemap.errors import ConfigError

__all__ = ["Section", "check_field", "choice", "flag", "load_toml", "num", "plain",
           "replace_sections", "sections_markdown", "sections_toml", "text", "texts", "toml_value"]


def num(default, lo=None, hi=None, *, source, doc, integer=False, lo_open=False, optional=False):
    return field(
        default=default,
        metadata=dict(kind="int" if integer else "float", lo=lo, hi=hi, lo_open=lo_open,
                      optional=optional, source=source, doc=doc),
    )


def choice(default, choices, *, source, doc, multi=False):
    # A registry's keys stay a live view, so a method registered later is a valid choice.
    choices = choices if isinstance(choices, KeysView) else tuple(choices)
    return field(
        default=default,
        metadata=dict(kind="multi" if multi else "choice", choices=choices, source=source,
                      doc=doc),
    )


def text(default, *, source, doc, optional=False):
    return field(default=default, metadata=dict(kind="text", optional=optional, source=source,
                                                doc=doc))


def texts(default, *, source, doc):
    """A non-empty list of names (e.g. the report's review classes)."""
    return field(default=default, metadata=dict(kind="texts", source=source, doc=doc))


def flag(default, *, source, doc):
    return field(default=default, metadata=dict(kind="bool", source=source, doc=doc))


def check_field(section: str, f: dataclasses.Field, value: Any) -> Any:
    """Return ``value`` normalised for field ``f``, or raise ConfigError naming ``section.key``."""
    meta = f.metadata
    key = f"{section}.{f.name}" if section else f.name
    kind = meta["kind"]
    if value is None and meta.get("optional"):
        return None
    if kind in ("int", "float"):
        lo, hi = meta["lo"], meta["hi"]
        allowed = _rangetext(lo, hi, meta["lo_open"], kind == "int")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number {allowed}, got {value!r}")
        if kind == "int":
            if isinstance(value, float) and not value.is_integer():
                raise ConfigError(f"{key} must be an integer {allowed}, got {value!r}")
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ConfigError(f"{key} must be a finite number {allowed}, got {value!r}")
        if (lo is not None and (value < lo or (meta["lo_open"] and value == lo))) or (
            hi is not None and value > hi
        ):
            raise ConfigError(f"{key} = {value!r} is out of range: allowed {allowed}")
        return value
    if kind == "choice":
        if value not in meta["choices"]:
            raise ConfigError(
                f"{key} = {value!r} is not allowed: choose one of {', '.join(meta['choices'])}"
            )
        return value
    if kind == "multi":
        if isinstance(value, str):
            value = (value,)
        if not isinstance(value, (list, tuple)) or not value:
            raise ConfigError(
                f"{key} must be a non-empty list drawn from {', '.join(meta['choices'])}, "
                f"got {value!r}"
            )
        bad = [v for v in value if v not in meta["choices"]]
        if bad:
            raise ConfigError(
                f"{key} contains {bad!r}: choose from {', '.join(meta['choices'])}"
            )
        return tuple(dict.fromkeys(value))
    if kind == "texts":
        if isinstance(value, str):
            value = (value,)
        if not isinstance(value, (list, tuple)) or not value or not all(
                isinstance(v, str) and v.strip() for v in value):
            raise ConfigError(f"{key} must be a non-empty list of names, got {value!r}")
        return tuple(dict.fromkeys(v.strip() for v in value))
    if kind == "text":
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    raise AssertionError(kind)


def _rangetext(lo, hi, lo_open, integer) -> str:
    what = "integer" if integer else "value"
    if lo is not None and hi is not None:
        return f"{lo} {'<' if lo_open else '<='} {what} <= {hi}"
    if lo is not None:
        return f"{what} {'>' if lo_open else '>='} {lo}"
    if hi is not None:
        return f"{what} <= {hi}"
    return "(any number)"


class Section:
    """Mixin: validates every field on construction; knows its TOML table name."""

    section: str = ""

    def __post_init__(self):
        for f in fields(self):
            value = check_field(self.section, f, getattr(self, f.name))
            object.__setattr__(self, f.name, value)
        self._check_relations()

    def _check_relations(self) -> None:
        """Cross-field checks; sections override."""

    def as_dict(self) -> dict[str, Any]:
        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}


def plain(value):
    return list(value) if isinstance(value, tuple) else value


def toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)


def replace_sections(base, data, sections, *, what: str = "configuration", keys=None):
    """``base`` (a dataclass of sections) with the sections of nested ``data``
    (``{section: {key: value}}``) replaced, every section and key checked.

    ``sections`` maps table names to section classes; ``keys(cls)`` gives a section's keys
    (default: all its fields); ``what`` names the kind of configuration in the messages.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"a {what} must be a table of sections, got {type(data).__name__}")
    keys = keys or (lambda cls: {f.name for f in fields(cls)})
    replaced = {}
    for name, values in data.items():
        if name not in sections:
            raise ConfigError(f"unknown {what} section [{name}]: allowed are "
                              f"{', '.join(sections)}")
        if not isinstance(values, Mapping):
            raise ConfigError(f"[{name}] must be a table of key = value, got {values!r}")
        known = keys(sections[name])
        for key in values:
            if key not in known:
                raise ConfigError(f"unknown {what} key {name}.{key}: [{name}] has "
                                  f"{', '.join(sorted(known))}")
        replaced[name] = dataclasses.replace(getattr(base, name), **values)
    return dataclasses.replace(base, **replaced)


def load_toml(path: str | Path, build: Callable[[dict[str, Any]], Any]) -> Any:
    """``build`` applied to the tables of the TOML file ``path``; every failure is a
    :class:`ConfigError` naming the file (missing, unreadable, not TOML, or a bad value)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist: check the --config path") from None
    except OSError as exc:
        raise ConfigError(f"config file {path} cannot be read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    try:
        return build(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def sections_toml(header: str, sections: Mapping[str, Any],
                  value: Callable[[str, dataclasses.Field], Any]) -> str:
    """Commented TOML of every field of ``sections`` (``{table: Section class}``): each key
    after a comment with its meaning and the source of its default, its value ``value(table,
    field)`` (an unset one commented out). ``header`` opens the file."""
    lines = [*(f"# {line}" for line in header.splitlines()), ""]
    for name, cls in sections.items():
        lines.append(f"[{name}]")
        for f in fields(cls):
            lines.append(f"# {f.metadata['doc']} ({f.metadata['source']})")
            shown = plain(value(name, f))
            lines.append(f"{f.name} = {toml_value(shown)}" if shown is not None else
                         f"# {f.name} = (unset)")
        lines.append("")
    return "\n".join(lines)


def sections_markdown(sections: Mapping[str, Any]) -> str:
    """The Markdown table of every field of ``sections``: key, default, source, meaning."""
    lines = ["| key | default | source | meaning |", "|---|---|---|---|"]
    for name, cls in sections.items():
        for f in fields(cls):
            default = plain(f.default)
            shown = "unset" if default is None else f"`{toml_value(default)}`"
            lines.append(f"| `{name}.{f.name}` | {shown} | {f.metadata['source']} | "
                         f"{f.metadata['doc']} |")
    return "\n".join(lines) + "\n"
