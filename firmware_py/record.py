"""Typed records: the firmware's parameters and state as numpy structured types.

Each block of the firmware (a PID, the prefilter, an estimator, a detector …) declares its
parameters and its state once, as a :class:`Record` of named fields with units. The firmware
composes the blocks' records into one parameter record and one state record, so the compiled
tick addresses everything by name (``s.depth_pid.integral``) and a test, a log or a report reads
the same names from numpy (``fw.state["depth_pid"]["integral"]``). Nothing is addressed by
position.

Records live in 1-element arrays (``Record.new()``); compiled code takes the array and works
on ``a[0]``, a view, so writes land in the array. :data:`kernel` is the one decorator of the
firmware's compiled functions: cached, no GIL, and numpy's error model (a division by zero
gives ±inf/NaN instead of raising: nothing raises inside the tick).

Parameters come from the firmware's data files (TOML): :func:`fill` copies a table into a
parameter record and refuses unknown and missing keys and out-of-range values, naming the file
and the key.
"""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np
from numba.core import caching

_PACKAGE = Path(__file__).resolve().parent


@functools.cache
def _package_stamp() -> str:
    """SHA-256 of every module of the firmware package (computed once per process)."""
    h = hashlib.sha256()
    for f in sorted(_PACKAGE.glob("*.py")):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


_KERNEL_CODES: set = set()
"""The code objects of every :data:`kernel`, the firmware's and those of tests and tools."""


class _PackageCacheLocator(caching.InTreeCacheLocator):
    """The on-disk cache of every kernel, stamped with the firmware package's sources.

    numba stamps a cached function with its own file only, but a kernel inlines kernels of
    other modules (the tick calls the PID's update; a test's front end calls the EPS's
    limit_speed): a change there must invalidate it too, or a stale compiled function runs (a
    test's kernel outside the package ran the EPS of before an edit).
    """

    @classmethod
    def from_function(cls, py_func, py_file):
        if py_func.__code__ not in _KERNEL_CODES:
            return None
        return super().from_function(py_func, py_file)

    def get_source_stamp(self):
        return _package_stamp(), super().get_source_stamp()


if _PackageCacheLocator not in caching.CacheImpl._locator_classes:
    caching.CacheImpl._locator_classes.insert(1, _PackageCacheLocator)

_njit = nb.njit(cache=True, nogil=True, error_model="numpy")


def kernel(fn):
    """Decorator of every compiled firmware function: cached (see
    :class:`_PackageCacheLocator`), no GIL, numpy's error model."""
    _KERNEL_CODES.add(fn.__code__)
    return _njit(fn)


class ParameterError(ValueError):
    """A data file does not fit its parameter record (the message names file and key)."""


@dataclass(frozen=True)
class F:
    """One field: name (with its unit in the name where it has one), unit, meaning, type.

    ``dtype`` is a numpy type string (``"f8"``, ``"i8"``, ``"?"`` …) or a :class:`Record`
    (a nested block); ``shape`` makes it a fixed-size array; ``init`` is the value a new
    record starts with; ``lo``/``hi`` bound a parameter loaded from a file.
    """

    name: str
    unit: str = ""
    doc: str = ""
    dtype: str | Record = "f8"
    shape: tuple[int, ...] = ()
    init: float = 0.0
    lo: float = -math.inf
    hi: float = math.inf


class Record:
    """A named structured type of :class:`F` fields (nested records allowed)."""

    def __init__(self, name: str, fields: Sequence[F], doc: str = ""):
        names = [f.name for f in fields]
        if len(set(names)) != len(names):
            raise ValueError(f"record {name}: duplicate field names")
        self.name = name
        self.doc = doc
        self.fields: tuple[F, ...] = tuple(fields)
        self.dtype = np.dtype(
            [(f.name, f.dtype.dtype if isinstance(f.dtype, Record) else f.dtype, f.shape)
             for f in fields], align=True)

    def __repr__(self) -> str:
        return f"Record({self.name!r}, {len(self.fields)} fields)"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def field(self, name: str) -> F:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"record {self.name}: no field {name!r}")

    def new(self) -> np.ndarray:
        """A 1-element array of this record with every field at its ``init``."""
        a = np.zeros(1, dtype=self.dtype)
        self.initialise(a[0])
        return a

    def initialise(self, r) -> None:
        """Set every field of the record view ``r`` to its ``init`` (recursively)."""
        for f in self.fields:
            if isinstance(f.dtype, Record):
                sub = r[f.name]
                if f.shape:
                    for i in np.ndindex(*f.shape):
                        f.dtype.initialise(sub[i])
                else:
                    f.dtype.initialise(sub)
            else:
                r[f.name] = f.init

    def as_dict(self, r) -> dict:
        """The record view ``r`` as plain Python values (reports; allocates)."""
        out = {}
        for f in self.fields:
            v = r[f.name]
            if isinstance(f.dtype, Record):
                out[f.name] = f.dtype.as_dict(v) if not f.shape else [
                    f.dtype.as_dict(v[i]) for i in range(f.shape[0])]
            elif f.shape:
                out[f.name] = np.asarray(v).tolist()
            else:
                out[f.name] = v.item() if hasattr(v, "item") else v
        return out


def fill(record: Record, r, table: Mapping, file: str, prefix: str = "",
         skip: Sequence[str] = ()) -> None:
    """Copy the scalar parameters of ``table`` into the record view ``r``.

    Every scalar field of ``record`` not in ``skip`` must be in ``table`` and nothing else may
    be (``skip`` fields are set by the caller, e.g. from a schedule). Values outside a field's
    [lo, hi] are refused; a boolean field takes true or false only.
    """
    wanted = {f.name: f for f in record.fields
              if f.name not in skip and not isinstance(f.dtype, Record) and not f.shape}
    unknown = sorted(set(table) - set(wanted))
    missing = sorted(set(wanted) - set(table))
    if unknown or missing:
        raise ParameterError(f"{file}: {prefix}: unknown keys {unknown}, missing keys {missing}")
    for name, f in wanted.items():
        v = table[name]
        if f.dtype == "?":
            if not isinstance(v, bool):
                raise ParameterError(f"{file}: {prefix}{name}: expected true or false, got "
                                     f"{v!r}")
            r[name] = v
            continue
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ParameterError(f"{file}: {prefix}{name}: expected a number, got {v!r}")
        v = float(v)
        if not (f.lo <= v <= f.hi) or math.isnan(v):
            raise ParameterError(f"{file}: {prefix}{name} = {v:g} {f.unit}: outside "
                                 f"[{f.lo:g}, {f.hi:g}]")
        r[name] = v


def row_outputs(outputs_a, state: np.ndarray, params: np.ndarray, X) -> np.ndarray:
    """One output per row of ``X`` from a block's compiled ``outputs_a(state, params, X, out)``
    on its 1-element record arrays (allocates: tools and checks, not the tick)."""
    X = np.ascontiguousarray(np.atleast_2d(X), dtype=np.float64)
    out = np.empty(len(X))
    outputs_a(state, params, X, out)
    return out
