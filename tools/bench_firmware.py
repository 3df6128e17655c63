"""``subeps bench firmware``: the tick per stage against its budget, ordinary and worst path.

The firmware flies the plant tick by tick as in the firmware process (:mod:`subeps.tools.wcet`:
``Plant.sensor_frame`` → ``FirmwareIO`` → the compiled tick → ``Plant.command``) with the probe
on; a :class:`~subeps.firmware_py.timing.Monitor` counts every tick against the budget file
(``--budget``, default ``firmware_py/data/budget_<vehicle>.toml`` at ``--rate``). Per repeat:

* the **ordinary** flight (:data:`~subeps.tools.wcet.ORDINARY`, ``--duration`` s): each stage's
  p50 / p99 / max and the whole tick's (the probe's total, begin to last mark);
* every **worst path** (:data:`~subeps.tools.wcet.PATHS`): each stage's p99 and max on the
  worst of them, and whether each path reached the branches it forces.

The table gives the median over the repeats with the range; ``headroom`` is the budget left
above the larger of the ordinary and the worst-path p99 (median), in % of the budget. Beside it:
allocations per tick (tracemalloc over the ordinary flight's frames replayed through the tick
and the monitor; must be 0), the probe's own cost (per mark, disabled and enabled, and the tick
with the probe off against on, from outside the tick, with a check that both give the same
outputs bit for bit), and issue 10's targets for the whole tick (p99 ≤ 50 µs, max ≤ 250 µs).

**Gate**: the exit status is 1 when a median p99 (ordinary or worst path, any stage or the
whole tick) exceeds its budget, or a worst path did not reach its branches — so a CI job can
run ``subeps bench firmware --budget FILE`` as a benchmark gate. Maxima are reported, not
gated: on a shared machine they measure the host's preemptions (several ms) as much as the
code. Results: ``bench/results/firmware_<vehicle>_<rate>hz.{json,txt,png}`` (JSON, the table,
the per-stage stacked time plot).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numba as nb
import numpy as np

from subeps.firmware_py import timing
from subeps.firmware_py.firmware import Firmware, tick
from subeps.firmware_py.timing import STAGES, TICK, Budget, Monitor, load_budget
from subeps.tools import wcet

TARGETS = {"tick_us_p99": 50.0, "tick_us_max": 250.0, "allocations_per_tick": 0}
"""Issue 10's targets for the whole tick (the campaign's budget)."""
ROWS = (*STAGES, "tick")
ALLOC_TICKS = 6_000


def _stats(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values),
            "repeats": len(values)}


def _percentiles(us: np.ndarray) -> dict[str, list[float]]:
    """p50 / p99 / max of each column of a (ticks, STAGES + tick) array [µs]."""
    return {"p50": np.percentile(us, 50, axis=0).tolist(),
            "p99": np.percentile(us, 99, axis=0).tolist(), "max": us.max(axis=0).tolist()}


@nb.njit(nogil=True, error_model="numpy")
def _timed_ticks(S, P, frames, times, out) -> None:
    """Tick on each frame; each tick's cycles from outside it into ``out``."""
    for k in range(frames.shape[0]):
        c0 = timing.read_cycle_counter()
        tick(S, P, frames[k], times[k], times[k])
        out[k] = timing.read_cycle_counter() - c0


def probe_off_on(vehicle: str, rate_hz: float, frames: np.ndarray, times: np.ndarray,
                 cpu: float, repeats: int) -> dict:
    """The tick replayed on the same frames with the probe off and on, timed from outside in
    one compiled loop: medians [µs] per repeat, and whether the two give the same state (less
    the probe) bit for bit."""
    fw = Firmware(vehicle, rate_hz, eps=True)
    out = np.zeros(len(frames), dtype=np.int64)
    med: dict[str, list[float]] = {"off": [], "on": []}
    finals: dict[str, np.ndarray] = {}
    for _ in range(repeats):
        for name, on in (("off", False), ("on", True)):
            S = fw.state.copy()
            S[0]["probe"]["enabled"] = on
            _timed_ticks(S, fw.params, frames, times, out)
            med[name].append(float(np.median(out[len(out) // 10:])) / cpu)
            finals[name] = S
    diff = [b - a for a, b in zip(med["off"], med["on"], strict=True)]
    return {"tick_us_median_probe_off": _stats(med["off"]),
            "tick_us_median_probe_on": _stats(med["on"]),
            "probe_cost_in_tick_us": _stats(diff),
            "bit_identical": wcet.same_state(finals["off"], finals["on"])}


def allocations(vehicle: str, rate_hz: float, budget: Budget, cpu: float,
                frames: np.ndarray, times: np.ndarray) -> dict:
    """Traced memory growth of the tick + the monitor's accounting (gc off), over two equal
    halves after a warm-up: a one-off cache shows in the first half only, a per-tick
    allocation in both; ``bytes_per_tick`` is the second half's growth per tick."""
    fw = Firmware(vehicle, rate_hz, eps=True)
    mon = Monitor(budget, fw.s["probe"], cpu)
    n = min(len(frames), ALLOC_TICKS)
    warm = n // 12                               # twice: untraced, then traced
    half = (n - 2 * warm) // 2
    if half < 1:
        raise SystemExit(f"bench firmware: {len(frames)} ordinary ticks are too few")

    def run(k0: int, k1: int) -> None:
        for k in range(k0, k1):
            fw.tick(times[k], frames[k], times[k])
            mon.account()

    run(0, warm)
    gc.collect()
    enabled = gc.isenabled()
    gc.disable()
    tracemalloc.start()
    try:
        run(warm, 2 * warm)
        before, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        run(2 * warm, 2 * warm + half)
        mid, _ = tracemalloc.get_traced_memory()
        run(2 * warm + half, 2 * warm + 2 * half)
        after, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
        if enabled:
            gc.enable()
    return {"ticks": 2 * half, "growth_first_half_bytes": mid - before,
            "growth_second_half_bytes": after - mid, "bytes_per_tick": (after - mid) / half,
            "peak_bytes": peak - before}


def _one_repeat(ordinary, worst, rate_hz: float, budget: Budget, cpu: float, vehicle: str):
    """(ordinary flight, its percentiles, {path: (flight, percentiles)})."""
    f = wcet.fly(ordinary, rate_hz, budget, cpu, vehicle=vehicle)
    paths = {}
    for p in worst:
        fl = wcet.fly(p, rate_hz, budget, cpu, vehicle=vehicle)
        paths[p.name] = (fl, _percentiles(fl.monitor.traced_us()))
    return f, _percentiles(f.monitor.traced_us()), paths


def bench_firmware(args: argparse.Namespace) -> dict:
    vehicle = args.vehicle
    rate = float(getattr(args, "rate", None) or 20.0)
    budget = load_budget(vehicle, rate, getattr(args, "budget", None))
    repeats = max(1, int(args.repeats))
    duration = float(getattr(args, "duration", None) or wcet.ORDINARY.duration_s)
    ordinary = replace(wcet.ORDINARY, duration_s=duration)
    names = [n for n in (getattr(args, "paths", None) or "").split(",") if n]
    known = {p.name: p for p in wcet.PATHS}
    if set(names) - set(known):
        raise SystemExit(f"bench firmware: unknown paths {sorted(set(names) - set(known))} "
                         f"(known: {', '.join(known)})")
    worst = [known[n] for n in names] if names else list(wcet.PATHS)
    cpu = timing.cycles_per_us()
    t0 = time.monotonic()
    runs = [_one_repeat(ordinary, worst, rate, budget, cpu, vehicle) for _ in range(repeats)]
    wall = time.monotonic() - t0
    first = runs[0][0]

    stages: dict[str, dict] = {}
    for i, name in enumerate(ROWS):
        row: dict = {"budget_us": budget.us(i),
                     "reason": budget.tick_reason if i == TICK else budget.stage_reason[i]}
        for q in ("p50", "p99", "max"):
            row[f"{q}_us"] = _stats([r[1][q][i] for r in runs])
        worst_p99, worst_max, worst_path = [], [], []
        for r in runs:
            by_path = {n: pc for n, (_, pc) in r[2].items()}
            name_p99 = max(by_path, key=lambda n, i=i: by_path[n]["p99"][i])
            worst_path.append(name_p99)
            worst_p99.append(by_path[name_p99]["p99"][i])
            worst_max.append(max(pc["max"][i] for pc in by_path.values()))
        row["worst_p99_us"] = _stats(worst_p99)
        row["worst_max_us"] = _stats(worst_max)
        row["worst_path"] = statistics.mode(worst_path)
        top = max(row["p99_us"]["median"], row["worst_p99_us"]["median"])
        row["headroom_pct"] = 100.0 * (budget.us(i) - top) / budget.us(i)
        row["overruns_ordinary"] = _stats([float(r[0].monitor.rec[0]["overruns"][i])
                                           for r in runs])
        stages[name] = row

    paths = {}
    for p in worst:
        fl = runs[0][2][p.name][0]
        paths[p.name] = {"doc": p.doc, "ticks": int(len(fl.times)), "facts": fl.facts,
                         "reaches": list(p.reaches), "missed": fl.missed(p.reaches),
                         "tick_p99_us": _stats([r[2][p.name][1]["p99"][TICK] for r in runs])}

    exceeded = gate(stages, paths)
    results: dict = {
        "results_name": f"firmware_{vehicle}_{rate:g}hz",
        "vehicle": vehicle, "rate_hz": rate, "budget_file": budget.file,
        "tick_budget_us": budget.tick_us, "tick_share": budget.tick_share,
        "cycles_per_us": cpu, "repeats": repeats, "ordinary_ticks": int(len(first.times)),
        "wall_s": wall, "stages": stages, "paths": paths,
        "tick_us_p50": stages["tick"]["p50_us"], "tick_us_p99": stages["tick"]["p99_us"],
        "tick_us_max": stages["tick"]["max_us"],
        "worst_path_tick_us_p99": stages["tick"]["worst_p99_us"],
        "worst_path_tick_us_max": stages["tick"]["worst_max_us"],
        **{f"stage_{n}_p99_us": stages[n]["p99_us"] for n in STAGES},
        **{f"stage_{n}_worst_p99_us": stages[n]["worst_p99_us"] for n in STAGES},
        "probe_cost_per_mark_ns": timing.probe_cost_ns(),
        "probe": probe_off_on(vehicle, rate, first.frames, first.times, cpu, repeats),
        "allocations": allocations(vehicle, rate, budget, cpu, first.frames, first.times),
        "targets": TARGETS,
        "gate": {"passed": not exceeded, "exceeded": exceeded},
    }
    results["table"] = table(results)
    out = Path(args.out).with_suffix("") if getattr(args, "out", None) else Path(
        "bench/results") / results["results_name"]
    out.parent.mkdir(parents=True, exist_ok=True)
    results["plot"] = str(plot(runs[0], budget, results, out.with_suffix(".png")))
    out.with_suffix(".txt").write_text(results["table"] + "\n")
    return results


def gate(stages: dict, paths: dict) -> list[str]:
    """What fails the benchmark gate: a stage (or the tick) whose median p99, ordinary or on
    its worst path, exceeds its budget; a worst path that missed a branch it forces."""
    out = [f"{n}: p99 {row['p99_us']['median']:.2f} µs (worst path "
           f"{row['worst_p99_us']['median']:.2f} µs, {row['worst_path']}) > budget "
           f"{row['budget_us']:g} µs" for n, row in stages.items()
           if max(row["p99_us"]["median"], row["worst_p99_us"]["median"]) > row["budget_us"]]
    return out + [f"path {n} missed {', '.join(v['missed'])}" for n, v in paths.items()
                  if v["missed"]]


def _cell(s: dict) -> str:
    return f"{s['median']:7.2f} [{s['min']:.2f}–{s['max']:.2f}]"


def table(r: dict) -> str:
    """The stage table as text (median [range] over the repeats, µs)."""
    probe = r["probe"]
    lines = [f"subeps bench firmware: {r['vehicle']} at {r['rate_hz']:g} Hz, budget "
             f"{Path(r['budget_file']).name} (tick {r['tick_budget_us']:g} µs = "
             f"{100 * r['tick_share']:g} % of the period), {r['repeats']} repeats, "
             f"{r['ordinary_ticks']} ordinary ticks + worst paths; median [min–max] µs",
             f"{'stage':<23}{'budget':>8}  {'p50':<22}{'p99':<22}{'max':<26}"
             f"{'worst-path p99':<22}{'worst-path max':<26}{'headroom':>8}  worst path"]
    for name, row in r["stages"].items():
        lines.append(f"{name:<23}{row['budget_us']:>8g}  {_cell(row['p50_us']):<22}"
                     f"{_cell(row['p99_us']):<22}{_cell(row['max_us']):<26}"
                     f"{_cell(row['worst_p99_us']):<22}{_cell(row['worst_max_us']):<26}"
                     f"{row['headroom_pct']:>7.0f}%  {row['worst_path']}")
    a, pc = r["allocations"], r["probe_cost_per_mark_ns"]
    lines += [f"allocations: {a['bytes_per_tick']:g} traced bytes per tick over {a['ticks']} "
              f"ticks (growth {a['growth_first_half_bytes']} B in the first half, "
              f"{a['growth_second_half_bytes']} B in the second; peak {a['peak_bytes']} B)",
              f"probe per mark: disabled {pc['disabled']['median']:.2f} ns, enabled "
              f"{pc['enabled']['median']:.2f} ns; tick (compiled replay) probe off "
              f"{probe['tick_us_median_probe_off']['median']:.2f} µs, on "
              f"{probe['tick_us_median_probe_on']['median']:.2f} µs (difference "
              f"{_cell(probe['probe_cost_in_tick_us']).strip()}); outputs bit-identical: "
              f"{probe['bit_identical']}",
              f"issue 10 targets: tick p99 ≤ {TARGETS['tick_us_p99']:g} µs "
              f"(ordinary {r['tick_us_p99']['median']:.1f}, worst path "
              f"{r['worst_path_tick_us_p99']['median']:.1f}), max ≤ "
              f"{TARGETS['tick_us_max']:g} µs (ordinary {r['tick_us_max']['median']:.1f}, "
              f"worst path {r['worst_path_tick_us_max']['median']:.1f})"]
    for name, p in r["paths"].items():
        lines.append(f"  path {name:<19} {p['ticks']:>6} ticks, tick p99 "
                     f"{p['tick_p99_us']['median']:6.2f} µs; "
                     + ("reached " + ", ".join(f"{k}={p['facts'].get(k, 0)}"
                                               for k in p["reaches"])
                        if not p["missed"] else f"MISSED {', '.join(p['missed'])}"))
    g = r["gate"]
    lines.append("gate: " + ("passed" if g["passed"] else "FAILED: " + "; ".join(g["exceeded"])))
    return "\n".join(lines)


def _windows(us: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(window index, each column's median, the tick's p90) over consecutive ``window`` ticks
    (medians: a tick the host preempted for ms would swamp a window's mean)."""
    n = max(window, (len(us) // window) * window)
    w = us[:n].reshape(-1, min(window, len(us)), us.shape[1])
    return np.arange(w.shape[0]), np.median(w, axis=1), np.percentile(w[:, :, TICK], 90, axis=1)


def plot(run, budget: Budget, r: dict, path: Path) -> Path:
    """Per-stage stacked time over the ordinary flight and over the worst paths one after
    another (each stage's median per 5 s window, stacked; the tick's p90 per window as a
    line), and each stage's p99 against its budget."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f, _, paths = run
    rate = r["rate_hz"]
    window = max(1, int(round(5.0 * rate)))
    fig, axes = plt.subplots(3, 1, figsize=(12, 12))
    colours = plt.cm.tab10(np.linspace(0, 1, len(STAGES)))
    segments = [("ordinary flight", f.monitor.traced_us())] + [
        ("worst paths", np.concatenate([fl.monitor.traced_us() for fl, _ in paths.values()]))]
    for ax, (title, us) in zip(axes[:2], segments, strict=True):
        k, med, p90 = _windows(us, window)
        t = k * window / rate
        ax.stackplot(t, med[:, :len(STAGES)].T, labels=STAGES, colors=colours)
        ax.plot(t, p90, color="k", lw=1, label="tick p90 per window")
        ax.set_ylim(0, 1.2 * float(np.max(p90)))
        ax.set_ylabel("µs per tick (median per 5 s window)")
        ax.set_title(f"{r['vehicle']} at {rate:g} Hz: {title}, stages stacked")
    x0 = 0.0
    for name, (fl, _) in paths.items():
        axes[1].axvline(x0, color="grey", lw=0.5)
        axes[1].text(x0, axes[1].get_ylim()[1] * 0.98, name, fontsize=7, rotation=90,
                     va="top")
        x0 += len(fl.times) / rate
    axes[0].set_xlabel("simulated time [s]")
    axes[1].set_xlabel("simulated time [s], the paths one after another")
    axes[0].legend(fontsize=7, ncol=2, loc="upper right")
    ax = axes[2]
    y = np.arange(len(ROWS))
    rows = [r["stages"][n] for n in ROWS]
    ax.barh(y - 0.2, [s["p99_us"]["median"] for s in rows], 0.4, label="ordinary p99")
    ax.barh(y + 0.2, [s["worst_p99_us"]["median"] for s in rows], 0.4, label="worst-path p99")
    ax.scatter([s["budget_us"] for s in rows], y, marker="|", s=300, color="k", zorder=3,
               label="budget")
    ax.set_yticks(y, ROWS)
    ax.set_xscale("log")
    ax.set_xlabel("µs")
    ax.invert_yaxis()
    ax.legend(fontsize=8)
    ax.set_title("p99 per stage against its budget (median over the repeats)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

