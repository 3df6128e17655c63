"""Run an SOE sweep: one chunk per speed, on any ``concurrent.futures.Executor``.

Every chunk is :func:`tools.soe.boundary.compute_speed` for one speed of the grid: a pure
function of (spec values, vehicle file, speed). In process (the default: one thread per CPU,
since the compiled integrator releases the GIL; ``SUBEPS_THREADS`` caps them), on local
processes (``workers``) or on a Dask distributed cluster (``scheduler``), the same chunks
compute the same numbers, and the table is assembled in speed order whatever order the chunks
finish in, so the tables are identical bit for bit. A tqdm progress bar counts finished speeds.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import time
from collections.abc import Callable
from contextlib import contextmanager

from tqdm import tqdm

from subeps.sim.vehicle import Vehicle
from subeps.tools.soe.boundary import compute_speed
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
        with in_process_executor() as ex:
            yield ex


def in_process_executor() -> cf.Executor:
    """Threads in this process, one per CPU (``SUBEPS_THREADS`` caps them, as for the batch
    integrator); a plain in-thread executor on one CPU."""
    from subeps.sim.integrate import _THREADS

    return cf.ThreadPoolExecutor(_THREADS, "subeps-soe") if _THREADS > 1 else InProcessExecutor()


def sweep(spec: dict, vehicle: Vehicle, executor: cf.Executor | None = None,
          progress: bool = True, on_result: Callable[[dict], None] | None = None) -> dict:
    """Compute every speed of the spec's grid; return the raw sweep (see :mod:`tools.soe.table`).

    ``executor`` defaults to :func:`in_process_executor`. Returns {"speeds": [...],
    "results": [per-speed result in speed order], "wall_s", "n_runs", "n_steps"}.
    """
    resolve(spec, vehicle)                 # fail here, not in a worker, on a bad spec
    speeds = speed_grid(spec)
    t0 = time.perf_counter()
    results: list[dict | None] = [None] * len(speeds)
    args = (spec, str(vehicle.path), vehicle.sha256)
    with tqdm(total=len(speeds), desc=f"SOE {vehicle.name}", unit="speed",
              disable=not progress, leave=False) as bar:
        own = executor is None
        ex = in_process_executor() if own else executor
        try:
            if isinstance(ex, InProcessExecutor):
                for i, s in enumerate(speeds):          # in order, so the bar moves
                    results[i] = compute_speed(*args, s)
                    if on_result:
                        on_result(results[i])
                    bar.update(1)
            else:
                futures = {ex.submit(compute_speed, *args, s): i for i, s in enumerate(speeds)}
                for fut in cf.as_completed(futures):
                    i = futures[fut]
                    results[i] = fut.result()
                    if on_result:
                        on_result(results[i])
                    bar.update(1)
        finally:
            if own:
                ex.shutdown()
    wall = time.perf_counter() - t0
    return {"speeds": speeds, "results": results, "wall_s": wall,
            "n_runs": sum(r["n_runs"] for r in results),
            "n_steps": sum(r["n_steps"] for r in results)}
