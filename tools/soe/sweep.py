"""Run an SOE sweep on any ``concurrent.futures.Executor``.

The nominal sweep has one chunk per casualty: :func:`tools.soe.boundary.compute_casualty`, every
speed in one batch. The robust sweep (``samples`` > 0) then runs rounds of one chunk per
perturbed vehicle with work left: :func:`tools.soe.robust.probe_sample`. Chunks are pure
functions of (spec values, vehicle file, casualty or sample index and its draws), so
in process (the default: the casualties one after the other, each batch split over the
integrator's threads; ``SUBEPS_THREADS`` caps them), on local processes (``workers``) or on a
Dask distributed cluster (``scheduler``) the same chunks compute the same numbers, and the
results are assembled in a fixed order whatever order the chunks finish in, so the tables are
identical bit for bit. In process the casualties run on one thread per CPU and the samples on
one process per CPU. A tqdm progress bar counts finished chunks.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import time
from collections.abc import Callable
from contextlib import contextmanager

from tqdm import tqdm

from subeps.sim.vehicle import Vehicle
from subeps.tools.soe.boundary import combine, compute_casualty, compute_histories
from subeps.tools.soe.spec import resolve, speed_grid


class InProcessExecutor(cf.Executor):
    """Runs each submitted call at once, in the calling thread (no pickling, no threads)."""

    def submit(self, fn, /, *args, **kwargs):
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 - handed to the caller through the future
            fut.set_exception(e)
        return fut


@contextmanager
def executor_for(workers: int | None = None, scheduler: str | None = None):
    """The executor named by the CLI options: in process, local processes or Dask."""
    if scheduler:
        from dask.distributed import Client

        client = Client(scheduler)
        try:
            yield client.get_executor()
        finally:
            client.close()
    elif workers and workers > 0:
        # spawn, not fork: a forked child would inherit the integrator's thread pool without
        # its threads (and numba state); each worker compiles the integrator once instead.
        ctx = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
            yield ex
    else:
        ex = in_process_executor()
        try:
            yield ex
        finally:
            ex.shutdown()


def in_process_executor() -> cf.Executor:
    """Threads in this process, one per CPU (``SUBEPS_THREADS`` caps them, as for the batch
    integrator): two casualties' batches in flight keep both cores busy while one of them is in
    its Python crew step or down to a few rows; a plain in-thread executor on one CPU."""
    from subeps.sim.integrate import _THREADS

    return cf.ThreadPoolExecutor(_THREADS, "subeps-soe") if _THREADS > 1 else InProcessExecutor()


def _run_chunks(ex: cf.Executor, calls: list[tuple], bar, on_result) -> list:
    """Submit every (fn, *args) call; return the results in call order."""
    results: list = [None] * len(calls)
    if isinstance(ex, InProcessExecutor):
        for i, (fn, *args) in enumerate(calls):     # in order, so the bar moves
            results[i] = fn(*args)
            if on_result:
                on_result(results[i])
            bar.update(1)
        return results
    futures = {ex.submit(fn, *args): i for i, (fn, *args) in enumerate(calls)}
    for fut in cf.as_completed(futures):
        i = futures[fut]
        results[i] = fut.result()
        if on_result:
            on_result(results[i])
        bar.update(1)
    return results


def assemble(spec: dict, vehicle: Vehicle, chunks: list[dict]) -> list[dict]:
    """Per-speed results (speed order) from the casualties' chunks: each casualty's band and
    the combined boundaries."""
    res = resolve(spec, vehicle)
    results = []
    for i, u in enumerate(speed_grid(spec)):
        bands = {c["casualty"]: c["bands"][i] for c in chunks}
        r = combine(res, u, bands)
        r["casualties"] = bands
        r["histories"] = {}
        r["n_runs"] = sum(b.get("n_runs", 0) for b in bands.values())
        results.append(r)
    return results


def limiting_edges(results: list[dict]) -> dict[str, list[tuple[float, float, str]]]:
    """Per casualty, the edge runs that bound the SOE: the deep edge of the casualty that
    limits z_max and the shallow edge of the one that limits z_min, at every speed."""
    out: dict[str, list] = {}
    for r in results:
        for key, edge, name in (("z_bottom_m", "deep", r["limiting_casualty"]),
                                ("z_top_m", "shallow", r["limiting_shallow"])):
            b = r["casualties"].get(name) if name else None
            if b is not None and b["exists"]:
                out.setdefault(name, []).append((r["speed_kn"], b[key], edge))
    return out


@contextmanager
def _robust_executor(ex: cf.Executor):
    """The robust phase's executor: the sweep's, except for the default in-process threads,
    where the samples' small batches run on one spawned process per CPU instead (one
    integrator thread each; threads in one process would serialise on the Python parts)."""
    from subeps.sim.integrate import _THREADS

    if not isinstance(ex, cf.ThreadPoolExecutor) or _THREADS < 2:
        yield ex
        return
    old = os.environ.get("SUBEPS_THREADS")
    os.environ["SUBEPS_THREADS"] = "1"          # inherited by the spawned workers
    try:
        pool = cf.ProcessPoolExecutor(_THREADS, mp_context=multiprocessing.get_context("spawn"))
    finally:
        if old is None:
            os.environ.pop("SUBEPS_THREADS")
        else:
            os.environ["SUBEPS_THREADS"] = old
    with pool:
        yield pool


class _NoBar:
    def update(self, n):
        pass


def sweep(spec: dict, vehicle: Vehicle, executor: cf.Executor | None = None,
          progress: bool = True, on_result: Callable[[dict], None] | None = None,
          samples: int = 0, record_every: int = 20) -> dict:
    """Compute the spec's SOE; return the raw sweep (see :mod:`tools.soe.table`).

    ``executor`` defaults to :func:`in_process_executor`. Returns {"speeds": [...], "results":
    [per-speed result in speed order], "robust": robust sweep or None, "wall_s",
    "nominal_wall_s", "n_runs", "n_steps"}.
    """
    res = resolve(spec, vehicle)           # fail here, not in a worker, on a bad spec
    speeds = speed_grid(spec)
    names = list(res.scenarios)
    t0 = time.perf_counter()
    own = executor is None
    ex = in_process_executor() if own else executor
    args = (spec, str(vehicle.path), vehicle.sha256)
    # the floodings (the longest chunks) first, so that two workers finish together
    order = sorted(names, key=lambda n: (not n.startswith("flooding"), n != "jam_dive"))
    with tqdm(total=len(names), desc=f"SOE {vehicle.name}", unit="casualty",
              disable=not progress, leave=False) as bar:
        done = _run_chunks(ex, [(compute_casualty, *args, n) for n in order], bar, on_result)
        chunks = [done[order.index(n)] for n in names]
        results = assemble(spec, vehicle, chunks)
        if record_every:
            todo = limiting_edges(results)
            hist = _run_chunks(ex, [(compute_histories, *args, n, e, record_every)
                                    for n, e in todo.items()], _NoBar(), None)
            for h in (h for hs in hist for h in hs):
                r = results[speeds.index(h["speed_kn"])]
                h["limiting"] = True
                r["histories"][f"{h['casualty']}:{h['edge']}"] = h
        nominal_wall = time.perf_counter() - t0
        robust = None
    if samples > 0:
        from subeps.tools.soe.robust import robust_sweep

        with tqdm(desc=f"robust SOE {vehicle.name} ({samples} samples)", unit="probe",
                  disable=not progress, leave=False) as rbar, _robust_executor(ex) as rex:
            robust = robust_sweep(spec, vehicle, results, samples,
                                  lambda calls: _run_chunks(rex, calls, rbar, None))
    if own:
        ex.shutdown()
    wall = time.perf_counter() - t0
    n_runs = sum(c["n_runs"] for c in chunks)
    n_steps = sum(c["n_steps"] for c in chunks)
    return {"speeds": speeds, "results": results, "robust": robust, "wall_s": wall,
            "nominal_wall_s": nominal_wall, "n_runs": n_runs, "n_steps": n_steps}
