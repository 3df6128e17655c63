"""Fly a campaign: N runs of (seed, index), judged, on any ``concurrent.futures.Executor``.

Every run is :func:`run_one`: sample the scenario of (seed, index), fly it with
:func:`subeps.hil.loop.run` (the real firmware with its EPS against the real plant with sensor
noise), judge it. A pure function of (spec, vehicle, seed, index), so in process, on local
processes (``workers``) or on a Dask cluster (``scheduler``) the same runs give the same
verdicts, and the report is assembled in index order whatever order they finish in
(:mod:`subeps.tools.soe.sweep` does the same for the SOE).

Each finished run is appended to ``DIR/runs.jsonl`` at once (one JSON line, flushed), so
Ctrl-C keeps every run done so far: the report is written from them (``complete: false``) and
the command exits non-zero; ``--resume`` reads the file and flies only the missing indices.
``DIR/campaign_state.json`` holds what a resume must agree with (vehicle, seed, spec digest).
Wall times go to ``DIR/campaign_run.json`` only, never into ``campaign.json``.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import multiprocessing
import signal
import time
from contextlib import contextmanager
from pathlib import Path

from tqdm import tqdm

from subeps.tools.campaign.spec import spec_digest
from subeps.tools.soe.sweep import InProcessExecutor


class CampaignError(RuntimeError):
    """A campaign cannot start or resume (the message says why and what to do)."""


def run_one(spec: dict, vehicle: str, seed: int, index: int) -> dict:
    """Sample, fly and judge run ``index``: {"index", "verdict", "timing"}."""
    from subeps.hil.loop import run
    from subeps.tools.campaign.envelope import load_envelope
    from subeps.tools.campaign.sample import sample_run
    from subeps.tools.campaign.verdict import judge

    env = load_envelope(vehicle)
    sc, labels = sample_run(spec, env, seed, index)
    t0 = time.perf_counter()
    rec = run(sc)
    t1 = time.perf_counter()
    v = judge(rec, env, spec["verdict"])
    t2 = time.perf_counter()
    v["index"] = index
    v["labels"] = labels
    return {"index": index, "verdict": v,
            "timing": {"run_s": t1 - t0, "judge_s": t2 - t1, "ticks": int(len(rec.truth))}}


def run_chunk(spec: dict, vehicle: str, seed: int, indices: list[int]) -> list[dict]:
    """:func:`run_one` over ``indices`` (one task of an executor)."""
    return [run_one(spec, vehicle, seed, i) for i in indices]


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the parent handles Ctrl-C


@contextmanager
def executor_for(workers: int | None = None, scheduler: str | None = None):
    """In this process (the default), ``workers`` local processes, or a Dask cluster."""
    if scheduler:
        from dask.distributed import Client

        client = Client(scheduler)
        try:
            yield client.get_executor()
        finally:
            client.close()
    elif workers and workers > 0:
        # spawn, not fork (the compiled integrator's thread pool does not survive a fork)
        ctx = multiprocessing.get_context("spawn")
        ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                    initializer=_ignore_sigint)
        try:
            yield ex
        except BaseException:        # Ctrl-C: stop the workers now, not after their chunks
            procs = list((getattr(ex, "_processes", None) or {}).values())
            ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                if p.is_alive():
                    p.terminate()
            raise
        ex.shutdown(wait=True)
    else:
        yield InProcessExecutor()


def _chunks(todo: list[int], size: int) -> list[list[int]]:
    return [todo[i:i + size] for i in range(0, len(todo), size)]


def read_runs(path: Path) -> dict[int, dict]:
    """The runs of ``runs.jsonl`` by index (a torn last line from a kill is skipped)."""
    done: dict[int, dict] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        done[int(r["index"])] = r
    return done


def _prepare(out: Path, spec: dict, vehicle: str, seed: int, resume: bool) -> dict[int, dict]:
    out.mkdir(parents=True, exist_ok=True)
    runs_path, state_path = out / "runs.jsonl", out / "campaign_state.json"
    state = {"vehicle": vehicle, "seed": seed, "spec_sha256": spec_digest(spec)}
    if runs_path.exists() and not resume:
        raise CampaignError(f"{out}: holds a campaign already ({runs_path.name}); continue it "
                            "with --resume or choose another --out")
    if resume:
        if not state_path.exists():
            raise CampaignError(f"{out}: no campaign to resume ({state_path.name} missing)")
        old = json.loads(state_path.read_text())
        diff = [k for k in state if old.get(k) != state[k]]
        if diff:
            raise CampaignError(f"{out}: --resume with another {', '.join(diff)} than the "
                                f"campaign there ({', '.join(f'{k}={old.get(k)}' for k in diff)})")
    state_path.write_text(json.dumps(state, indent=1) + "\n")
    return read_runs(runs_path)


def fly(spec: dict, vehicle: str, seed: int, runs: int, out: Path, *,
        workers: int | None = None, scheduler: str | None = None, resume: bool = False,
        progress: bool = True, chunk: int | None = None) -> tuple[dict[int, dict], bool, dict]:
    """Fly the missing runs of ``range(runs)`` into ``out/runs.jsonl``.

    Returns (runs by index, interrupted, wall facts). Ctrl-C stops the flying and returns what
    was done (``interrupted`` True).
    """
    done = _prepare(out, spec, vehicle, seed, resume)
    todo = [i for i in range(runs) if i not in done]
    t0 = time.perf_counter()
    interrupted = False
    n_new = 0
    with open(out / "runs.jsonl", "a") as fh, \
            tqdm(total=runs, initial=runs - len(todo), desc=f"campaign {vehicle} seed {seed}",
                 unit="run", disable=not progress, leave=False) as bar:

        def take(r: dict) -> None:
            nonlocal n_new
            fh.write(json.dumps(r, allow_nan=False) + "\n")
            fh.flush()
            done[r["index"]] = r
            n_new += 1
            bar.update(1)

        try:
            with executor_for(workers, scheduler) as ex:
                if isinstance(ex, InProcessExecutor):
                    for i in todo:
                        take(run_one(spec, vehicle, seed, i))
                else:
                    # local processes: chunks of up to 10 runs, so the bar moves; a cluster:
                    # up to 25, fewer tasks for its scheduler
                    n_workers, cap = (workers, 10) if workers else (8, 25)
                    size = chunk or max(1, min(cap, math.ceil(len(todo) / (4 * n_workers))))
                    futures = [ex.submit(run_chunk, spec, vehicle, seed, c)
                               for c in _chunks(todo, size)]
                    try:
                        for fut in cf.as_completed(futures):
                            for r in fut.result():
                                take(r)
                    finally:
                        for f in futures:
                            f.cancel()
        except KeyboardInterrupt:
            interrupted = True
    wall = {"wall_s": time.perf_counter() - t0, "runs_flown": n_new,
            "executor": (f"dask {scheduler}" if scheduler else
                         f"processes x{workers}" if workers else "in process")}
    return done, interrupted, wall
