"""Declarative validation of vehicle and spec files (TOML).

Every number in a vehicle file carries a source. A section (TOML table) gives a default
``source = "..."`` for the plain numbers in it; any entry may instead be an inline table
``{ value = ..., source = "..." }`` with its own source. Estimates say so in their source
(the word ``estimate``). Loading strips the sources into a parallel tree so that code reads
plain values and tools can still report where each number came from.

A schema is a nested dict: section name -> sub-schema dict, leaf key -> a ``Field``.
Unknown, missing and mistyped keys raise :class:`SchemaError` naming the file, the dotted key
and what was expected.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class SchemaError(ValueError):
    """A vehicle/spec file does not match its schema."""


@dataclass(frozen=True)
class Field:
    """One leaf of a schema.

    kind: "float", "int", "str", "bool", "floats" (list of numbers), "tables" (array of
    tables validated against ``item``).
    """

    kind: str
    required: bool = True
    default: Any = None
    unit: str = ""
    doc: str = ""
    min: float | None = None
    max: float | None = None
    length: int | None = None
    item: dict | None = None
    choices: tuple | None = None

    def expected(self) -> str:
        s = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true/false",
             "floats": "a list of numbers", "tables": "an array of tables"}[self.kind]
        if self.length is not None:
            s += f" of length {self.length}"
        if self.unit:
            s += f" [{self.unit}]"
        if self.choices:
            s += f" (one of {', '.join(map(str, self.choices))})"
        return s


def F(unit: str = "", doc: str = "", **kw) -> Field:
    """A required float field."""
    return Field("float", unit=unit, doc=doc, **kw)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check_leaf(path: str, key: str, field: Field, raw: Any, file: str) -> tuple[Any, str | None]:
    """Return (value, own_source) for one leaf, or raise."""
    own_source = None
    if isinstance(raw, dict) and field.kind in ("float", "int", "floats") and "value" in raw:
        extra = set(raw) - {"value", "source"}
        if extra:
            raise SchemaError(f"{file}: {path}{key}: unknown key(s) {sorted(extra)} "
                              "in a value table (expected 'value' and 'source')")
        own_source = raw.get("source")
        if own_source is not None and not isinstance(own_source, str):
            raise SchemaError(f"{file}: {path}{key}.source: expected a string")
        raw = raw["value"]
    where = f"{file}: {path}{key}"
    k = field.kind
    if k == "float":
        if not _is_number(raw):
            raise SchemaError(f"{where}: expected {field.expected()}, got {raw!r}")
        val: Any = float(raw)
        if not math.isfinite(val):
            raise SchemaError(f"{where}: expected a finite number, got {raw!r}")
    elif k == "int":
        if not isinstance(raw, int) or isinstance(raw, bool):
            raise SchemaError(f"{where}: expected {field.expected()}, got {raw!r}")
        val = raw
    elif k == "str":
        if not isinstance(raw, str):
            raise SchemaError(f"{where}: expected {field.expected()}, got {raw!r}")
        val = raw
    elif k == "bool":
        if not isinstance(raw, bool):
            raise SchemaError(f"{where}: expected {field.expected()}, got {raw!r}")
        val = raw
    elif k == "floats":
        if not isinstance(raw, list) or not all(_is_number(x) for x in raw):
            raise SchemaError(f"{where}: expected {field.expected()}, got {raw!r}")
        if field.length is not None and len(raw) != field.length:
            raise SchemaError(f"{where}: expected {field.expected()}, got length {len(raw)}")
        val = [float(x) for x in raw]
        if not all(math.isfinite(x) for x in val):
            raise SchemaError(f"{where}: expected finite numbers")
    elif k == "tables":
        if not isinstance(raw, list) or not all(isinstance(x, dict) for x in raw):
            raise SchemaError(f"{where}: expected {field.expected()}, got {raw!r}")
        val = [validate_tree(x, field.item or {}, file, f"{path}{key}[{i}].")[0]
               for i, x in enumerate(raw)]
    else:  # pragma: no cover - schema authoring error
        raise AssertionError(k)
    if field.choices is not None and val not in field.choices:
        raise SchemaError(f"{where}: expected {field.expected()}, got {val!r}")
    for bound, ok in ((field.min, lambda v, b: v >= b), (field.max, lambda v, b: v <= b)):
        if bound is None:
            continue
        vals = val if isinstance(val, list) else [val]
        if k in ("float", "int", "floats") and not all(ok(v, bound) for v in vals):
            rng = f"[{field.min}, {field.max}]"
            raise SchemaError(f"{where}: {val!r} is outside the allowed range {rng}")
    return val, own_source


def validate_tree(raw: dict, schema: dict, file: str, path: str = "",
                  need_sources: bool = False,
                  inherited_source: str | None = None) -> tuple[dict, dict]:
    """Validate ``raw`` against ``schema``; return (values, sources) trees."""
    values: dict = {}
    sources: dict = {}
    section_source = raw.get("source", inherited_source) if isinstance(raw, dict) else None
    if "source" in raw and not isinstance(raw["source"], str):
        raise SchemaError(f"{file}: {path}source: expected a string")
    allowed = set(schema) | ({"source"} if need_sources else set())
    unknown = [k for k in raw if k not in allowed]
    if unknown:
        raise SchemaError(f"{file}: unknown key {path}{unknown[0]!r}; expected one of: "
                          f"{', '.join(sorted(schema))}")
    for key, sub in schema.items():
        if isinstance(sub, dict):
            if key not in raw:
                raise SchemaError(f"{file}: missing section [{path}{key}]")
            if not isinstance(raw[key], dict):
                raise SchemaError(f"{file}: {path}{key}: expected a table")
            values[key], sources[key] = validate_tree(raw[key], sub, file, f"{path}{key}.",
                                                      need_sources, section_source)
            continue
        if key not in raw:
            if sub.required:
                raise SchemaError(f"{file}: missing key {path}{key} "
                                  f"(expected {sub.expected()}{': ' + sub.doc if sub.doc else ''})")
            values[key] = sub.default
            continue
        val, own = _check_leaf(path, key, sub, raw[key], file)
        values[key] = val
        src = own or section_source
        if need_sources and sub.kind in ("float", "int", "floats") and not src:
            raise SchemaError(f"{file}: {path}{key} has no source: give the section a "
                              "'source' or the entry {{ value = ..., source = ... }}")
        sources[key] = src
    return values, sources


def load_toml(path: Path, schema: dict, need_sources: bool = False) -> tuple[dict, dict]:
    """Read and validate a TOML file; return (values, sources)."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SchemaError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise SchemaError(f"{path}: not valid TOML: {e}") from None
    return validate_tree(raw, schema, str(path), need_sources=need_sources)
