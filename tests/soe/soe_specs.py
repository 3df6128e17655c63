"""Coarse SOE specs for the tests (few speeds, coarse grids, shorter runs): keep the suite fast."""

from __future__ import annotations

import copy

from subeps.tools.soe.spec import SECTIONS


def with_overrides(spec: dict, **overrides) -> dict:
    """A copy of ``spec`` with ``section__key=value`` overrides (e.g. search__tolerance_m=2)."""
    s = copy.deepcopy(spec)
    for key, value in overrides.items():
        section, name = key.split("__")
        assert name in s[section], f"no key {section}.{name} in the spec"
        s[section][name] = value
    return s


def coarse(spec: dict, *, only=None, speeds=(2.0, 20.0, 6.0), **overrides) -> dict:
    """A coarse test spec: few speeds, 40 m grid, 2 m bisection, shorter runs.

    ``only``: the casualty sections (a name or a tuple) kept enabled; ``speeds`` is
    (min, max, step) in kn.
    """
    lo, hi, step = speeds
    s = with_overrides(spec, speeds__min_kn=lo, speeds__max_kn=hi, speeds__step_kn=step,
                       search__coarse_step_m=40.0, search__tolerance_m=2.0,
                       jam_dive__duration_s=90.0, flooding__duration_s=240.0,
                       jam_rise__duration_s=120.0, sail_jam_dive__duration_s=120.0,
                       sail_jam_rise__duration_s=120.0)
    if only is not None:
        keep = (only,) if isinstance(only, str) else tuple(only)
        for c in SECTIONS:
            s[c]["enabled"] = c in keep
    return with_overrides(s, **overrides)
