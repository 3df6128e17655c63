"""Fixed-step classical Runge–Kutta (RK4), single and batch, compiled with numba.

A model supplies a compiled derivative kernel ``f(x, u, p, out, scratch)`` that writes ẋ into
``out`` without allocating; ``scratch`` is a float64 work vector of ``SCRATCH`` elements that the
caller owns (one per thread). :func:`make_integrator` builds, for that kernel, a single-vehicle
stepper and a batch stepper that advances N independent scenarios (rows of X and U) in parallel.
Both call the same compiled RK4 stage code, so a batch row and a single run agree.
The batch splits its rows over a small thread pool (the kernels release the GIL); rows are
independent, so the result does not depend on the split. ``SUBEPS_THREADS`` caps the threads.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numba as nb
import numpy as np

SCRATCH = 64


def work_array(n_state: int) -> np.ndarray:
    """Scratch for ``Integrator.steps``: four RK4 stages, a trial state and kernel scratch."""
    return np.empty((5 + (SCRATCH + n_state - 1) // n_state, n_state))


class Integrator(NamedTuple):
    """Compiled RK4 steppers for one derivative kernel.

    ``steps(x, u, p, dt, n, work)``: advance x in place by n steps; ``work`` is a
    (5 + ceil(SCRATCH / n_state), n_state) scratch array (see :func:`work_array`).
    ``batch(X, U, p, dt, n)``: advance every row of X in place by n steps with the matching row
    of U (threads over rows). ``batch_track(X, U, p, dt, n, t0, idx, ext)`` does the same
    and keeps, per row, the extrema of the states ``idx`` (int64, the first one timed) after
    every step in ``ext`` (N, 2 + 2·len(idx)): max, time of max, min, time of min of the first,
    then max and min of each other one. The tracking only reads the states: every trajectory
    is the same as ``batch``'s.
    """

    steps: object
    batch: object
    batch_track: object


def make_integrator(f) -> Integrator:
    """Build RK4 steppers around the compiled derivative kernel ``f``."""

    @nb.njit(cache=False, nogil=True)
    def rk4_steps(x, u, p, dt, n, work):
        k1 = work[0]
        k2 = work[1]
        k3 = work[2]
        k4 = work[3]
        xt = work[4]
        s = work[5:].ravel()
        m = x.shape[0]
        h2 = 0.5 * dt
        h6 = dt / 6.0
        for _ in range(n):
            f(x, u, p, k1, s)
            for i in range(m):
                xt[i] = x[i] + h2 * k1[i]
            f(xt, u, p, k2, s)
            for i in range(m):
                xt[i] = x[i] + h2 * k2[i]
            f(xt, u, p, k3, s)
            for i in range(m):
                xt[i] = x[i] + dt * k3[i]
            f(xt, u, p, k4, s)
            for i in range(m):
                x[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])

    @nb.njit(cache=False, nogil=True)
    def rk4_rows(X, U, p, dt, n, lo, hi):
        m = X.shape[1]
        work = np.empty((5 + (SCRATCH + m - 1) // m, m))
        for j in range(lo, hi):
            rk4_steps(X[j], U[j], p, dt, n, work)

    @nb.njit(cache=False, nogil=True)
    def rk4_rows_track(X, U, p, dt, n, t0, idx, ext, lo, hi):
        m = X.shape[1]
        work = np.empty((5 + (SCRATCH + m - 1) // m, m))
        for j in range(lo, hi):
            x = X[j]
            for k in range(n):
                rk4_steps(x, U[j], p, dt, 1, work)
                a = x[idx[0]]
                if a > ext[j, 0]:
                    ext[j, 0] = a
                    ext[j, 1] = t0 + (k + 1) * dt
                if a < ext[j, 2]:
                    ext[j, 2] = a
                    ext[j, 3] = t0 + (k + 1) * dt
                for c in range(1, idx.shape[0]):
                    b = x[idx[c]]
                    if b > ext[j, 2 + 2 * c]:
                        ext[j, 2 + 2 * c] = b
                    if b < ext[j, 3 + 2 * c]:
                        ext[j, 3 + 2 * c] = b

    def _split(kernel, rows, *args):
        if rows < 2 * _MIN_ROWS_PER_THREAD or _THREADS == 1:
            kernel(*args, 0, rows)
            return
        bounds = np.linspace(0, rows, _THREADS + 1).astype(np.int64)
        futures = [_pool().submit(kernel, *args, int(bounds[i]), int(bounds[i + 1]))
                   for i in range(_THREADS)]
        for fut in futures:
            fut.result()

    def rk4_batch(X, U, p, dt, n):
        _split(rk4_rows, X.shape[0], X, U, p, dt, n)

    def rk4_batch_track(X, U, p, dt, n, t0, idx, ext):
        _split(rk4_rows_track, X.shape[0], X, U, p, dt, n, t0, idx, ext)

    return Integrator(rk4_steps, rk4_batch, rk4_batch_track)


_THREADS = max(1, min(os.cpu_count() or 1, int(os.environ.get("SUBEPS_THREADS", "0") or 0)
                      or (os.cpu_count() or 1)))
_MIN_ROWS_PER_THREAD = 16
_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=_THREADS, thread_name_prefix="subeps-rk4")
    return _POOL
