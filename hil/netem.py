"""A seeded UDP impairment proxy on 127.0.0.1 (a small ``netem``) for the HIL link.

The plant sends to the proxy's ``listen`` port instead of the firmware's HIL port; the proxy
forwards each datagram to the ``upstream`` address (the firmware) from its own socket, so the
firmware (a ``udpin`` end) answers the proxy, which forwards the replies back to whoever sent
last on the listen side. One ICD message is one datagram (see :mod:`hil.links.mavlink_udp`), so
datagram impairments are message impairments.

Per direction (``up`` = plant → firmware = sensor frames, ``down`` = firmware → plant =
actuator frames) an :class:`Impairment` gives, drawn from one seeded ``random.Random`` per
direction (the same seed and the same traffic give the same decisions):

* ``loss``       probability a datagram is dropped;
* ``delay_s`` + uniform ``jitter_s`` added before it is sent on;
* ``duplicate``  probability a second copy is sent (after ``dup_gap_s``);
* ``reorder``    probability a datagram is held back until the next one in that direction has
  gone (or ``hold_max_s`` has passed), i.e. the two swap places;
* ``blackouts``  windows ``(first, count)`` of datagram indices (0-based, per direction) that are
  all dropped; ``count`` may be ``math.inf`` (from ``first`` on, forever). In lockstep and in
  real time the plant sends one sensor datagram per step, so on ``up`` index = step k.

Bounded: at most ``max_queue`` datagrams wait; the proxy thread stops by itself after
``idle_stop_s`` of silence in both directions or ``max_run_s`` in all, and on :meth:`stop`.
Counters per direction are in :attr:`stats` (``rx``, ``tx``, ``lost``, ``blackout``,
``duplicated``, ``reordered``, ``delayed``, ``overflow``) and go to JSON with :meth:`report`.

``python -m subeps.hil.netem --upstream PORT [--listen PORT] --loss-up 0.1 ... --seed 1`` runs one
from the command line and prints ``READY listen=<port>``.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import random
import select
import socket
import sys
import threading
import time
from collections import Counter
from dataclasses import asdict, dataclass, field

Address = tuple[str, int]
MAX_DATAGRAM = 65535
DIRECTIONS = ("up", "down")


@dataclass(frozen=True)
class Impairment:
    """What happens to the datagrams of one direction (see the module docstring)."""

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    dup_gap_s: float = 0.0005
    reorder: float = 0.0
    hold_max_s: float = 0.05
    blackouts: tuple[tuple[int, float], ...] = ()

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability, got {getattr(self, name)}")
        if self.delay_s < 0 or self.jitter_s < 0 or self.dup_gap_s < 0 or self.hold_max_s < 0:
            raise ValueError("delays must be non-negative")

    def blacked_out(self, index: int) -> bool:
        return any(first <= index < first + count for first, count in self.blackouts)


@dataclass
class _Direction:
    imp: Impairment
    rng: random.Random
    index: int = 0
    held: tuple[bytes, float] | None = None      # a datagram waiting to be reordered
    stats: Counter[str] = field(default_factory=Counter)


class NetemProxy:
    """The proxy; ``start()`` runs it in a daemon thread, ``stop()`` ends it (idempotent)."""

    def __init__(self, upstream: Address, up: Impairment | None = None,
                 down: Impairment | None = None, seed: int = 0,
                 listen: Address = ("127.0.0.1", 0), idle_stop_s: float = 30.0,
                 max_run_s: float = 3600.0, max_queue: int = 10_000) -> None:
        if listen[0] != "127.0.0.1" or upstream[0] != "127.0.0.1":
            raise ValueError("the proxy stays on 127.0.0.1")
        self.upstream = upstream
        self.dirs = {"up": _Direction(up or Impairment(), random.Random(f"{seed}/up")),
                     "down": _Direction(down or Impairment(), random.Random(f"{seed}/down"))}
        self.idle_stop_s, self.max_run_s, self.max_queue = idle_stop_s, max_run_s, max_queue
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(listen)
        self._listen = self._front.getsockname()
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.bind(("127.0.0.1", 0))
        for s in (self._front, self._back):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.setblocking(False)
        self._client: Address | None = None
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._n = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.stopped_because = ""

    # ---- public ------------------------------------------------------------------------------
    @property
    def listen(self) -> Address:
        return self._listen

    @property
    def stats(self) -> dict[str, dict[str, int]]:
        return {d: dict(self.dirs[d].stats) for d in DIRECTIONS}

    def set_upstream(self, upstream: Address) -> None:
        """Point the proxy at a new firmware (e.g. after a restart on another port)."""
        self.upstream = upstream

    def start(self) -> NetemProxy:
        self._thread = threading.Thread(target=self._run, name="netem", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for s in (self._front, self._back):
            s.close()

    def report(self) -> dict:
        return {"upstream": list(self.upstream), "listen": list(self.listen),
                "impairments": {d: asdict(self.dirs[d].imp) for d in DIRECTIONS},
                "stats": self.stats, "stopped_because": self.stopped_because}

    def __enter__(self) -> NetemProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- the loop ----------------------------------------------------------------------------
    def _push(self, when: float, direction: str, data: bytes) -> None:
        d = self.dirs[direction]
        if len(self._queue) >= self.max_queue:
            d.stats["overflow"] += 1
            return
        self._n += 1
        heapq.heappush(self._queue, (when, self._n, direction, data))

    def _admit(self, direction: str, data: bytes, now: float) -> None:
        d = self.dirs[direction]
        imp = d.imp
        i = d.index
        d.index += 1
        d.stats["rx"] += 1
        # draw every decision for every datagram so the stream of choices depends on the seed
        # and the datagram count only
        r_loss, r_dup, r_reo, r_jit = (d.rng.random() for _ in range(4))
        if imp.blacked_out(i):
            d.stats["blackout"] += 1
            return
        if r_loss < imp.loss:
            d.stats["lost"] += 1
            return
        when = now + imp.delay_s + imp.jitter_s * r_jit
        if imp.delay_s > 0 or imp.jitter_s > 0:
            d.stats["delayed"] += 1
        if d.held is not None:                   # the held one goes right after this one
            held, _ = d.held
            d.held = None
            self._push(when, direction, data)
            self._push(when, direction, held)
        elif r_reo < imp.reorder:
            d.stats["reordered"] += 1
            d.held = (data, now + imp.hold_max_s)
        else:
            self._push(when, direction, data)
        if r_dup < imp.duplicate:
            d.stats["duplicated"] += 1
            self._push(when + imp.dup_gap_s, direction, data)

    def _send_due(self, now: float) -> None:
        for d_name, d in self.dirs.items():      # a held datagram waits at most hold_max_s
            if d.held is not None and d.held[1] <= now:
                self._push(now, d_name, d.held[0])
                d.held = None
        while self._queue and self._queue[0][0] <= now:
            _, _, direction, data = heapq.heappop(self._queue)
            try:
                if direction == "up":
                    self._back.sendto(data, self.upstream)
                elif self._client is not None:
                    self._front.sendto(data, self._client)
                else:
                    continue
                self.dirs[direction].stats["tx"] += 1
            except OSError:
                self.dirs[direction].stats["tx_error"] += 1

    def _run(self) -> None:
        start = last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last > self.idle_stop_s:
                self.stopped_because = "idle"
                break
            if now - start > self.max_run_s:
                self.stopped_because = "max_run"
                break
            wait = 0.05
            if self._queue:
                wait = min(wait, max(self._queue[0][0] - now, 0.0))
            if any(d.held for d in self.dirs.values()):
                wait = min(wait, 0.001)
            try:
                ready, _, _ = select.select([self._front, self._back], [], [], wait)
            except (OSError, ValueError):
                break
            now = time.monotonic()
            for sock in ready:
                while True:
                    try:
                        data, sender = sock.recvfrom(MAX_DATAGRAM)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        continue                 # ICMP unreachable from a dead peer
                    last = now
                    if sock is self._front:
                        self._client = sender
                        self._admit("up", data, now)
                    else:
                        self._admit("down", data, now)
            self._send_due(time.monotonic())
        if not self.stopped_because:
            self.stopped_because = "stop"


def _blackouts(text: str) -> tuple[tuple[int, float], ...]:
    """``"100:10,400:inf"`` → ((100, 10), (400, inf))."""
    out = []
    for part in filter(None, text.split(",")):
        first, _, count = part.partition(":")
        out.append((int(first), math.inf if count in ("inf", "") else float(count)))
    return tuple(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m subeps.hil.netem", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--upstream", type=int, required=True, help="firmware HIL port")
    p.add_argument("--listen", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--idle-stop", type=float, default=30.0)
    p.add_argument("--max-run", type=float, default=3600.0)
    for d in DIRECTIONS:
        p.add_argument(f"--loss-{d}", type=float, default=0.0)
        p.add_argument(f"--delay-{d}", type=float, default=0.0)
        p.add_argument(f"--jitter-{d}", type=float, default=0.0)
        p.add_argument(f"--dup-{d}", type=float, default=0.0)
        p.add_argument(f"--reorder-{d}", type=float, default=0.0)
        p.add_argument(f"--blackout-{d}", default="", help="FIRST:COUNT[,...] datagram indices")
    a = p.parse_args(argv)
    imps = {d: Impairment(loss=getattr(a, f"loss_{d}"), delay_s=getattr(a, f"delay_{d}"),
                          jitter_s=getattr(a, f"jitter_{d}"), duplicate=getattr(a, f"dup_{d}"),
                          reorder=getattr(a, f"reorder_{d}"),
                          blackouts=_blackouts(getattr(a, f"blackout_{d}")))
            for d in DIRECTIONS}
    proxy = NetemProxy(("127.0.0.1", a.upstream), imps["up"], imps["down"], a.seed,
                       listen=("127.0.0.1", a.listen), idle_stop_s=a.idle_stop,
                       max_run_s=a.max_run).start()
    print(f"READY listen={proxy.listen[1]}", flush=True)
    try:
        while proxy._thread is not None and proxy._thread.is_alive():
            proxy._thread.join(0.5)
    except KeyboardInterrupt:
        pass
    proxy.stop()
    print("DONE " + json.dumps(proxy.report(), default=str), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
