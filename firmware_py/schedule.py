"""Coefficient schedules: tables of gains or model coefficients against one scheduling variable.

The EPS linear approximation models (a₀, a₁, b₀, c₀) and the autopilot gains change with speed
(plane lift and hull damping grow with U²), so both are stored as small tables at a few speeds
and linearly interpolated each tick. Outside the table the end values are held (no
extrapolation); a non-finite scheduling variable keeps the last values.

The tick path is scalar Python arithmetic over tuples, writing into a preallocated list, so it
allocates nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence


class SpeedSchedule:
    """Piecewise-linear table ``column(x)`` for named columns at breakpoints ``x``.

    ``at(x)`` writes the interpolated row into ``values`` (same order as ``names``) and returns
    nothing; ``value(name)`` is for set-up code, not for the tick.
    """

    def __init__(self, breakpoints: Sequence[float], columns: Mapping[str, Sequence[float]]):
        bp = tuple(float(b) for b in breakpoints)
        if len(bp) < 1 or any(not math.isfinite(b) for b in bp):
            raise ValueError("schedule: breakpoints must be one or more finite numbers")
        if any(b1 <= b0 for b0, b1 in zip(bp, bp[1:], strict=False)):
            raise ValueError(f"schedule: breakpoints must increase strictly, got {bp}")
        if not columns:
            raise ValueError("schedule: at least one column is needed")
        rows = []
        for name, col in columns.items():
            c = tuple(float(v) for v in col)
            if len(c) != len(bp):
                raise ValueError(f"schedule: column {name!r} has {len(c)} values for "
                                 f"{len(bp)} breakpoints")
            if any(not math.isfinite(v) for v in c):
                raise ValueError(f"schedule: column {name!r} has a non-finite value")
            rows.append(c)
        self.names: tuple[str, ...] = tuple(columns)
        self.breakpoints = bp
        # table[k] is the row of all columns at breakpoint k
        self._table: tuple[tuple[float, ...], ...] = tuple(zip(*rows, strict=True))
        self._n = len(self.names)
        self._index = {n: i for i, n in enumerate(self.names)}
        # _diff[k][j] = table[k][j] − table[k−1][j] (k ≥ 1): the same float the interpolation
        # would compute each call
        self._diff: tuple[tuple[float, ...], ...] = ((),) + tuple(
            tuple(b - a for a, b in zip(r0, r1, strict=True))
            for r0, r1 in zip(self._table, self._table[1:], strict=False))
        self.values: list[float] = list(self._table[0])
        self._x = math.nan       # the x of the last interpolation: ``at(x)`` again is a no-op
        self._k = 1              # segment of the last interpolation (search starts there)

    def index(self, name: str) -> int:
        """Position of column ``name`` in ``values`` (set-up time)."""
        return self._index[name]

    def value(self, name: str) -> float:
        """Last interpolated value of ``name`` (set-up and test code)."""
        return self.values[self._index[name]]

    def at(self, x: float) -> None:
        """Interpolate every column at ``x`` into ``values``.

        Schedules shared by several users at the same x (the EPS channels at the present speed)
        interpolate once: a repeated x returns at once, the values being a function of x only.
        """
        if x == self._x or not math.isfinite(x):
            return
        self._x = x
        bp = self.breakpoints
        vals = self.values
        if x <= bp[0] or len(bp) == 1:
            row = self._table[0]
            for j in range(self._n):
                vals[j] = row[j]
            return
        last = len(bp) - 1
        if x >= bp[last]:
            row = self._table[last]
            for j in range(self._n):
                vals[j] = row[j]
            return
        # the k with bp[k−1] < x ≤ bp[k] (as the linear search from 1 finds it), from the last k
        k = self._k
        while k > 1 and bp[k - 1] >= x:
            k -= 1
        while bp[k] < x:
            k += 1
        self._k = k
        b0 = bp[k - 1]
        w = (x - b0) / (bp[k] - b0)
        r0 = self._table[k - 1]
        d = self._diff[k]
        for j in range(self._n):
            vals[j] = r0[j] + w * d[j]
