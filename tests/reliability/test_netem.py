"""The impairment proxy itself: seeded, counts what it did, bounded, stops by itself."""

from __future__ import annotations

import math
import socket
import time

import pytest

from subeps.hil.netem import Impairment, NetemProxy

pytestmark = pytest.mark.reliability(
    area="Links", row="netem proxy: loss, duplication, reordering, delay, blackouts",
    expected="seeded; every action counted per direction; stops by itself")


@pytest.fixture
def echo():
    """An upstream UDP socket (the 'firmware') that the test answers by hand."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    yield s
    s.close()


def client() -> socket.socket:
    c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c.bind(("127.0.0.1", 0))
    c.settimeout(0.3)
    return c


def drain(s: socket.socket, until_s: float = 0.3) -> list[bytes]:
    got = []
    s.settimeout(until_s)
    while True:
        try:
            got.append(s.recv(65535))
        except TimeoutError:
            return got


def send_through(up: Impairment, n: int, seed: int, echo: socket.socket) -> tuple[list, dict]:
    with NetemProxy(echo.getsockname(), up=up, seed=seed) as proxy:
        c = client()
        got: list[int] = []
        for i in range(n):
            c.sendto(i.to_bytes(4, "big"), proxy.listen)
            if i % 20 == 0:
                got += [int.from_bytes(b, "big") for b in drain(echo, 0.002)]
        got += [int.from_bytes(b, "big") for b in drain(echo)]
        c.close()
        return got, proxy.stats["up"]


@pytest.mark.parametrize("p", [0.01, 0.1, 0.5])
def test_loss_rate_is_seeded_and_counted(p, echo) -> None:
    got, st = send_through(Impairment(loss=p), 2000, 4, echo)
    lost = 2000 - len(got)
    assert st["rx"] == 2000 and st.get("lost", 0) == lost and st["tx"] == len(got)
    assert abs(lost / 2000 - p) < 4 * math.sqrt(p * (1 - p) / 2000) + 0.005
    again, _ = send_through(Impairment(loss=p), 2000, 4, echo)
    assert again == got                                   # same seed, same drops


def test_duplicate_reorder_blackout(echo) -> None:
    got, st = send_through(Impairment(duplicate=0.2), 500, 1, echo)
    assert len(got) == 500 + st["duplicated"] and st["duplicated"] > 50
    got, st = send_through(Impairment(reorder=0.2, hold_max_s=0.2), 500, 2, echo)
    assert sorted(got) == list(range(500)) and got != list(range(500))
    swaps = sum(1 for a, b in zip(got, got[1:], strict=False) if b < a)
    assert swaps == st["reordered"] > 50
    got, st = send_through(Impairment(blackouts=((100, 50), (400, math.inf))), 500, 3, echo)
    assert got == [*range(100), *range(150, 400)] and st["blackout"] == 150


def test_delay_and_reply_path(echo) -> None:
    with NetemProxy(echo.getsockname(), up=Impairment(delay_s=0.1),
                    down=Impairment(delay_s=0.05)) as proxy:
        c = client()
        t0 = time.monotonic()
        c.sendto(b"ping", proxy.listen)
        data, back = echo.recvfrom(100)
        t1 = time.monotonic()
        echo.sendto(b"pong", back)                       # the 'firmware' answers the proxy
        assert c.recv(100) == b"pong"
        t2 = time.monotonic()
        c.close()
        assert data == b"ping" and 0.09 < t1 - t0 < 0.3 and 0.04 < t2 - t1 < 0.25
        assert proxy.stats["up"]["delayed"] == 1 and proxy.stats["down"]["delayed"] == 1


def test_stops_by_itself_and_stays_on_loopback(echo) -> None:
    proxy = NetemProxy(echo.getsockname(), idle_stop_s=0.2).start()
    proxy._thread.join(2.0)
    assert not proxy._thread.is_alive() and proxy.stopped_because == "idle"
    proxy.stop()
    with pytest.raises(ValueError):
        NetemProxy(("0.0.0.0", 9))
    with pytest.raises(ValueError):
        Impairment(loss=1.5)
