"""Per-stage timing of the tick: a cycle-counter probe, budgets from a data file, overrun counts.

Like ArduPilot's ``AP_Scheduler``, which gives every task a ``max_time_micros``, measures it and
counts its overruns, the tick marks the end of each of its :data:`STAGES` and a budget file
(``data/budget_<vehicle>.toml``, :func:`load_budget`) gives each stage a budget in µs and the
whole tick a share of the period, each with its reason.

* **Probe** (:data:`PROBE`, in the firmware state at ``state["probe"]``): :func:`begin` at the
  start of the tick, :func:`mark` at the end of each stage. A mark reads the processor's cycle
  counter (``llvm.readcyclecounter``: the TSC on x86, constant-rate and monotonic on every
  current x86 part): a few ns, no call into the operating system, no allocation. It is off by
  default (``enabled``, a run option); a disabled probe costs one predictable branch per mark.
  ``cycles`` holds each stage's time in the last tick (0: not reached — the stale-sensor path
  returns after ``validate`` with the rest of its work in ``casualty``), ``total`` the tick from
  ``begin`` to its last mark, the sum of ``cycles`` exactly. :func:`cycles_per_us` calibrates
  the counter against the monotonic clock, once, outside the tick.
* **Monitor** (:class:`Monitor`, :data:`MONITOR`): after each tick, outside it, :func:`account`
  compares each stage and the whole tick with its budget, counts the overruns, keeps the
  maximum, the sum and a histogram (p50/p99 without keeping every tick) and, optionally, each
  tick's stage times in a preallocated trace (plots). It allocates nothing.

The stages and the issue's names for them (issue 14): validate = sensor validation; navigation
= depth rate and heave estimation; orders; eps_speed_depth = the EPS speed and depth channels
(with the EPS override's expiry); depth_stage; eps_pitch = the EPS pitch channel;
attitude_heading_speed = the attitude, heading and speed stages; detectors = the casualty
detectors; casualty = the recovery or the held safe state overriding the autopilot's commands
(the override stage); output = the command check and output.
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from subeps.firmware_py.record import F, ParameterError, Record, kernel

STAGES = ("validate", "navigation", "orders", "eps_speed_depth", "depth_stage", "eps_pitch",
          "attitude_heading_speed", "detectors", "casualty", "output")
"""The stages of the tick, in order (budget files name these)."""
N_STAGES = len(STAGES)
(ST_VALIDATE, ST_NAVIGATION, ST_ORDERS, ST_EPS_SPEED_DEPTH, ST_DEPTH_STAGE, ST_EPS_PITCH,
 ST_ATTITUDE, ST_DETECTORS, ST_CASUALTY, ST_OUTPUT) = range(N_STAGES)
TICK = N_STAGES
"""Index of the whole tick in the monitor's arrays (after the stages)."""

DATA_DIR = Path(__file__).with_name("data")
N_BINS = 4000
BIN_US = 0.1
"""The monitor's histograms: 4000 bins of 0.1 µs (to 400 µs; the last bin takes the rest)."""

PROBE = Record("timing_probe", (
    F("enabled", "", "marks are taken", "?"),
    F("start", "cycles", "counter at the start of the tick", "i8"),
    F("last", "cycles", "counter at the last mark", "i8"),
    F("cycles", "cycles", "each stage's time in the last tick (0: not reached)", "i8",
      shape=(N_STAGES,)),
    F("total", "cycles", "the last tick from its start to its last mark", "i8"),
))

MONITOR = Record("timing_monitor", (
    F("budget", "cycles", "each stage's budget, then the whole tick's", "i8",
      shape=(N_STAGES + 1,)),
    F("bin_cycles", "cycles", "width of a histogram bin", "i8", init=1),
    F("ticks", "", "ticks accounted", "i8"),
    F("overruns", "", "ticks in which each stage (last: the whole tick) exceeded its budget",
      "i8", shape=(N_STAGES + 1,)),
    F("max", "cycles", "longest time of each", "i8", shape=(N_STAGES + 1,)),
    F("sum", "cycles", "time of each summed over the ticks", "i8", shape=(N_STAGES + 1,)),
    F("hist", "", "ticks per bin of bin_cycles (the last bin open-ended)", "i8",
      shape=(N_STAGES + 1, N_BINS)),
    F("last_over", "", "what overran in the last tick: bit i stage i, bit TICK the tick", "i8"),
), "Overrun counts and time statistics of the probe's stages against a budget.")


@intrinsic
def read_cycle_counter(typingctx):
    """The processor's cycle counter (llvm.readcyclecounter) as int64."""
    sig = types.int64()

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=fnty)
        return builder.call(fn, [])

    return sig, codegen


@kernel
def begin(t) -> None:
    """Start of a tick: clear the stage times and take the first mark."""
    if t.enabled:
        for i in range(N_STAGES):
            t.cycles[i] = 0
        c = read_cycle_counter()
        t.start = c
        t.last = c


@kernel
def mark(t, stage: int) -> None:
    """End of ``stage``: its time since the previous mark."""
    if t.enabled:
        c = read_cycle_counter()
        t.cycles[stage] += c - t.last
        t.last = c
        t.total = c - t.start


@kernel
def account(m, t, trace) -> int:
    """After a tick (outside it): count each stage and the whole tick of the probe ``t``
    against the budgets of the monitor ``m``; max, sum, histogram; the tick's times into row
    ``ticks % len(trace)`` of ``trace`` (an int64 array of N_STAGES + 1 columns; 0 rows: none).
    Returns the bits of what overran (bit TICK: the whole tick)."""
    bits = 0
    last_bin = N_BINS - 1
    row = m.ticks % trace.shape[0] if trace.shape[0] > 0 else -1
    for i in range(N_STAGES + 1):
        c = t.total if i == TICK else t.cycles[i]
        if c > m.budget[i]:
            m.overruns[i] += 1
            bits |= 1 << i
        if c > m.max[i]:
            m.max[i] = c
        m.sum[i] += c
        b = c // m.bin_cycles
        m.hist[i, 0 if b < 0 else (b if b < last_bin else last_bin)] += 1
        if row >= 0:
            trace[row, i] = c
    m.ticks += 1
    m.last_over = bits
    return bits


@kernel
def _marks(t, n: int) -> int:
    """``n`` ticks of begin + one mark per stage, nothing else (the probe's own cost)."""
    acc = 0
    for _ in range(n):
        begin(t)
        for s in range(N_STAGES):
            mark(t, s)
        acc += t.total
    return acc


def cycles_per_us(seconds: float = 0.05) -> float:
    """Cycle-counter ticks per microsecond, measured against the monotonic clock."""
    probe = PROBE.new()
    probe[0]["enabled"] = True
    rates = []
    for _ in range(3):
        begin(probe[0])
        t0 = time.perf_counter_ns()
        while time.perf_counter_ns() - t0 < seconds * 1e9:
            pass
        mark(probe[0], 0)
        t1 = time.perf_counter_ns()
        rates.append(probe[0]["total"] / ((t1 - t0) / 1e3))
    return float(np.median(rates))


def probe_cost_ns(n: int = 200_000, repeats: int = 5) -> dict:
    """The probe's own cost per mark [ns], disabled and enabled: ``n`` ticks of begin + one
    mark per stage in a compiled loop, timed with the monotonic clock; the median and range
    over ``repeats``. (A benchmark figure, not a test.)"""
    probe = PROBE.new()
    out = {}
    for name, on in (("disabled", False), ("enabled", True)):
        probe[0]["enabled"] = on
        _marks(probe[0], 100)
        per = []
        for _ in range(repeats):
            t0 = time.perf_counter_ns()
            _marks(probe[0], n)
            per.append((time.perf_counter_ns() - t0) / (n * (N_STAGES + 1)))
        out[name] = {"median": float(np.median(per)), "min": min(per), "max": max(per),
                     "repeats": repeats}
    return out


# ------------------------------------------------------------------------------ budgets
class BudgetError(ParameterError):
    """A budget file is malformed (the message names the file and the key)."""


@dataclass(frozen=True)
class Budget:
    """The timing budget of one vehicle's tick at one rate (from :func:`load_budget`)."""

    file: str
    rate_hz: float
    stage_us: tuple[float, ...]
    """Budget of each of :data:`STAGES` [µs], in their order."""
    stage_reason: tuple[str, ...]
    tick_share: float
    """Share of the period the whole tick may take."""
    tick_reason: str

    @property
    def period_us(self) -> float:
        return 1e6 / self.rate_hz

    @property
    def tick_us(self) -> float:
        """The whole tick's budget [µs]: its share of the period."""
        return self.tick_share * self.period_us

    def us(self, i: int) -> float:
        """Budget of stage ``i`` (``TICK``: the whole tick) [µs]."""
        return self.tick_us if i == TICK else self.stage_us[i]

    def scaled(self, factor: float) -> Budget:
        """The same budget with every figure times ``factor`` (tests: a budget every tick
        overruns)."""
        return Budget(self.file, self.rate_hz, tuple(b * factor for b in self.stage_us),
                      self.stage_reason, self.tick_share * factor, self.tick_reason)


def budget_path(vehicle: str = "suboff70") -> Path:
    return DATA_DIR / f"budget_{vehicle}.toml"


def _reason(t: dict, file: str, key: str) -> str:
    r = t.get("reason")
    if not isinstance(r, str) or not r.strip():
        raise BudgetError(f"{file}: {key}.reason: missing (every budget says why)")
    return r


def _number(t: dict, name: str, file: str, key: str, lo: float, hi: float) -> float:
    v = t.get(name)
    if isinstance(v, bool) or not isinstance(v, int | float) or not (lo < v <= hi):
        raise BudgetError(f"{file}: {key}.{name} = {v!r}: expected a number in ({lo:g}, {hi:g}]")
    return float(v)


def _keys(t, want: set[str], file: str, key: str) -> dict:
    if not isinstance(t, dict):
        raise BudgetError(f"{file}: {key}: expected a table")
    unknown, missing = sorted(set(t) - want), sorted(want - set(t))
    if unknown or missing:
        raise BudgetError(f"{file}: {key}: unknown keys {unknown}, missing keys {missing}")
    return t


def load_budget(vehicle: str = "suboff70", rate_hz: float = 20.0,
                path: str | Path | None = None) -> Budget:
    """The budget of ``vehicle``'s tick at ``rate_hz`` from ``path`` (default
    ``data/budget_<vehicle>.toml``). Layout::

        source = "how the figures were set"
        [stages.validate]   budget_us = 2.0   reason = "..."     # one table per stage
        [rates.20]          tick_share = 0.005   reason = "..."  # one table per rate [Hz]

    Every stage of :data:`STAGES` exactly once, every figure with a non-empty reason, the rate
    asked for among the file's, and the stage budgets adding up to at most the tick's;
    anything else is a :class:`BudgetError` naming the file and the key."""
    f = Path(path) if path is not None else budget_path(vehicle)
    file = str(f)
    try:
        doc = tomllib.loads(f.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise BudgetError(f"{file}: {e}") from e
    _keys(doc, {"source", "stages", "rates"}, file, "top level")
    stages = _keys(doc["stages"], set(STAGES), file, "stages")
    us, why = [], []
    for name in STAGES:
        t = _keys(stages[name], {"budget_us", "reason"}, file, f"stages.{name}")
        why.append(_reason(t, file, f"stages.{name}"))
        us.append(_number(t, "budget_us", file, f"stages.{name}", 0.0, 1e6))
    rates = doc["rates"]
    if not isinstance(rates, dict):
        raise BudgetError(f"{file}: rates: expected a table of rates")
    chosen = None
    for key, t in rates.items():
        try:
            hz = float(key)
        except ValueError:
            raise BudgetError(f"{file}: rates.{key}: not a rate in Hz") from None
        if not (hz > 0.0 and math.isfinite(hz)):
            raise BudgetError(f"{file}: rates.{key}: not a rate in Hz")
        _keys(t, {"tick_share", "reason"}, file, f"rates.{key}")
        if abs(hz - rate_hz) <= 1e-9 * rate_hz:
            chosen = (_number(t, "tick_share", file, f"rates.{key}", 0.0, 1.0),
                      _reason(t, file, f"rates.{key}"))
    if chosen is None:
        raise BudgetError(f"{file}: rates: no budget for {rate_hz:g} Hz (the file has "
                          f"{', '.join(rates) or 'none'})")
    b = Budget(file, float(rate_hz), tuple(us), tuple(why), *chosen)
    if sum(us) > b.tick_us:
        raise BudgetError(f"{file}: the stage budgets add up to {sum(us):g} µs, more than the "
                          f"tick's {b.tick_us:g} µs at {rate_hz:g} Hz (rates.{rate_hz:g})")
    return b


# ------------------------------------------------------------------------------ monitor
class Monitor:
    """Overrun counting of one firmware's probe against a :class:`Budget` (enables the probe).

    Call :meth:`account` after every tick (it returns the overrun bits, :data:`TICK` for the
    whole tick); :meth:`report` gives the counts and the per-stage p50 / p99 / max. ``trace``
    rows keep each tick's stage times (a ring of that many ticks) for plots.
    """

    def __init__(self, budget: Budget, probe, cycles_per_us_: float | None = None,
                 trace: int = 0) -> None:
        self.budget = budget
        self.probe = probe
        self.cpu = float(cycles_per_us_ or cycles_per_us())
        self.rec = MONITOR.new()
        m = self.rec[0]
        for i in range(N_STAGES + 1):
            m["budget"][i] = int(budget.us(i) * self.cpu)
        m["bin_cycles"] = max(1, int(round(BIN_US * self.cpu)))
        self.trace = np.zeros((trace, N_STAGES + 1), dtype=np.int64)
        probe["enabled"] = True

    def account(self) -> int:
        """Account the tick just run (compiled; allocates nothing)."""
        return account(self.rec[0], self.probe, self.trace)

    @property
    def ticks(self) -> int:
        return int(self.rec[0]["ticks"])

    @property
    def tick_overruns(self) -> int:
        return int(self.rec[0]["overruns"][TICK])

    def traced_us(self) -> np.ndarray:
        """The traced ticks' times [µs] in tick order (rows: ticks, columns: STAGES + tick)."""
        n, cap = self.ticks, self.trace.shape[0]
        if n <= cap:
            return self.trace[:n] / self.cpu
        k = n % cap
        return np.concatenate((self.trace[k:], self.trace[:k])) / self.cpu

    def quantile_us(self, i: int, q: float) -> float | None:
        """Upper edge of the histogram bin holding quantile ``q`` of stage ``i`` [µs] (the
        maximum if it falls in the open last bin); None before any tick."""
        m = self.rec[0]
        n = int(m["ticks"])
        if n == 0:
            return None
        cum = np.cumsum(m["hist"][i])
        b = int(np.searchsorted(cum, q * n))
        if b >= N_BINS - 1:
            return float(m["max"][i]) / self.cpu
        return min((b + 1) * int(m["bin_cycles"]), int(m["max"][i])) / self.cpu

    def report(self) -> dict:
        """Budgets, overrun counts and p50 / p99 / max / mean per stage and for the tick
        (allocates: for summaries, not per tick)."""
        m = self.rec[0]
        n = max(int(m["ticks"]), 1)
        rows = {}
        for i, name in enumerate((*STAGES, "tick")):
            rows[name] = {"budget_us": self.budget.us(i), "overruns": int(m["overruns"][i]),
                          "p50_us": self.quantile_us(i, 0.5),
                          "p99_us": self.quantile_us(i, 0.99),
                          "max_us": float(m["max"][i]) / self.cpu,
                          "mean_us": float(m["sum"][i]) / n / self.cpu}
        return {"budget_file": self.budget.file, "rate_hz": self.budget.rate_hz,
                "tick_share": self.budget.tick_share, "ticks": int(m["ticks"]),
                "cycles_per_us": self.cpu, "stages": rows}
