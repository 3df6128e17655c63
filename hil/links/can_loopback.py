"""A CAN bus shared by processes on one host over TCP on 127.0.0.1 (no kernel CAN needed).

:class:`LoopbackHub` is the bus: a relay that accepts TCP clients and forwards every frame a
client sends to all other clients, in arrival order — like a CAN bus without arbitration
delays. :class:`LoopbackBus` is a python-can ``BusABC`` client, so cantools, ``can.Logger``
and our :class:`~hil.links.can_bus.CanLink` work on it unchanged. Frames sent while a client
is not yet connected are lost to it, as on a real bus.

Once the project declares the entry point
``[project.entry-points."can.interface"]``
``subeps_loopback = "subeps.hil.links.can_loopback:LoopbackBus"``
it is also ``can.Bus(interface="subeps_loopback", channel="127.0.0.1:PORT")``.

Run a standalone hub: ``python -m subeps.hil.links.can_loopback --port 0`` (prints the address).
Protocol: the hub greets each client with ``sCAN``; then each frame is one record,
``<dIBBB`` (timestamp s, arbitration id, flags, dlc, data length) + data bytes.
"""

from __future__ import annotations

import argparse
import ipaddress
import select
import selectors
import socket
import struct
import threading
import time
from collections import deque
from typing import Any

import can
from can import BusABC, CanOperationError

_HEADER = struct.Struct("<dIBBB")
HELLO = b"sCAN"  # sent by the hub once a client is on the bus
_EXTENDED, _REMOTE, _ERROR, _FD, _BRS, _ESI = (1 << i for i in range(6))
MAX_DATA = 64


def _require_loopback(host: str) -> None:
    try:
        if ipaddress.ip_address(socket.gethostbyname(host)).is_loopback:
            return
    except (OSError, ValueError):
        pass
    raise ValueError(f"{host!r} is not a loopback address: the CAN loopback stays on this host")


def pack_frame(msg: can.Message) -> bytes:
    """One wire record for ``msg``."""
    flags = (
        (_EXTENDED if msg.is_extended_id else 0)
        | (_REMOTE if msg.is_remote_frame else 0)
        | (_ERROR if msg.is_error_frame else 0)
        | (_FD if msg.is_fd else 0)
        | (_BRS if msg.bitrate_switch else 0)
        | (_ESI if msg.error_state_indicator else 0)
    )
    data = bytes(msg.data or b"")[:MAX_DATA]
    stamp = msg.timestamp or time.time()
    return _HEADER.pack(stamp, msg.arbitration_id, flags, msg.dlc, len(data)) + data


def split_records(buf: bytearray) -> list[bytes]:
    """Remove and return the complete records at the start of ``buf``."""
    out = []
    pos = 0
    while len(buf) - pos >= _HEADER.size:
        length = _HEADER.size + buf[pos + _HEADER.size - 1]
        if len(buf) - pos < length:
            break
        out.append(bytes(buf[pos : pos + length]))
        pos += length
    del buf[:pos]
    return out


def complete_records(buf: bytearray) -> tuple[int, int]:
    """(number, total length) of the complete records at the start of ``buf``."""
    count = pos = 0
    size, end = _HEADER.size, len(buf)
    while end - pos >= size:
        length = size + buf[pos + size - 1]
        if end - pos < length:
            break
        pos += length
        count += 1
    return count, pos


def unpack_frame(record: bytes, channel: str) -> can.Message:
    """Inverse of :func:`pack_frame`."""
    stamp, arbitration_id, flags, dlc, _ = _HEADER.unpack_from(record)
    if not flags:  # the common case: a classic data frame with an 11-bit id
        return can.Message(timestamp=stamp, arbitration_id=arbitration_id,
                           is_extended_id=False, dlc=dlc, data=record[_HEADER.size :],
                           channel=channel, is_rx=True, check=False)
    return can.Message(
        timestamp=stamp,
        arbitration_id=arbitration_id,
        is_extended_id=bool(flags & _EXTENDED),
        is_remote_frame=bool(flags & _REMOTE),
        is_error_frame=bool(flags & _ERROR),
        is_fd=bool(flags & _FD),
        bitrate_switch=bool(flags & _BRS),
        error_state_indicator=bool(flags & _ESI),
        dlc=dlc,
        data=record[_HEADER.size :],
        channel=channel,
        is_rx=True,
        check=False,
    )


class LoopbackHub:
    """TCP relay on 127.0.0.1 that forms one CAN bus out of its connected clients."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        _require_loopback(host)
        self._server = socket.create_server((host, port))
        self._server.setblocking(False)
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._server, selectors.EVENT_READ)
        self._clients: dict[socket.socket, tuple[bytearray, bytearray]] = {}
        self._want_write: set[socket.socket] = set()
        self._wake_r, self._wake_w = socket.socketpair()
        self._sel.register(self._wake_r, selectors.EVENT_READ)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames_relayed = 0

    @property
    def address(self) -> tuple[str, int]:
        return self._server.getsockname()[:2]

    @property
    def channel(self) -> str:
        """Channel string for :class:`LoopbackBus`: ``host:port``."""
        host, port = self.address
        return f"{host}:{port}"

    def start(self) -> LoopbackHub:
        """Serve in a daemon thread."""
        self._thread = threading.Thread(target=self.serve_forever, name="can-hub", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        while not self._stop.is_set():
            for key, events in self._sel.select(timeout=0.5):
                sock = key.fileobj
                if sock is self._server:
                    self._accept()
                elif sock is self._wake_r:
                    self._wake_r.recv(64)
                else:
                    if events & selectors.EVENT_READ:
                        self._read(sock)  # type: ignore[arg-type]
                    if events & selectors.EVENT_WRITE and sock in self._clients:
                        self._write(sock)  # type: ignore[arg-type]
        self._shutdown_sockets()

    def _accept(self) -> None:
        try:
            conn, _ = self._server.accept()
        except BlockingIOError:
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._clients[conn] = (bytearray(), bytearray(HELLO))
        self._sel.register(conn, selectors.EVENT_READ)
        self._write(conn)

    def _drop(self, sock: socket.socket) -> None:
        self._clients.pop(sock, None)
        self._want_write.discard(sock)
        self._sel.unregister(sock)
        sock.close()

    def _read(self, sock: socket.socket) -> None:
        try:
            data = sock.recv(1 << 16)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(sock)
            return
        inbuf = self._clients[sock][0]
        inbuf.extend(data)
        count, end = complete_records(inbuf)  # relay whole records, as received, in one go
        if not count:
            return
        blob = bytes(inbuf[:end])
        del inbuf[:end]
        self.frames_relayed += count
        for other, (_, outbuf) in list(self._clients.items()):
            if other is not sock:
                was_empty = not outbuf
                outbuf.extend(blob)
                if was_empty:
                    self._write(other)

    def _write(self, sock: socket.socket) -> None:
        outbuf = self._clients[sock][1]
        try:
            sent = sock.send(outbuf)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError:
            self._drop(sock)
            return
        del outbuf[:sent]
        if bool(outbuf) != (sock in self._want_write):  # (de)register interest in writing
            self._want_write.symmetric_difference_update({sock})
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if outbuf else 0)
            self._sel.modify(sock, events)

    def _shutdown_sockets(self) -> None:
        for sock in list(self._clients):
            self._drop(sock)
        self._sel.close()
        self._server.close()
        self._wake_r.close()
        self._wake_w.close()

    def stop(self) -> None:
        """Stop serving and close every connection."""
        self._stop.set()
        if self._thread is not None:
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass
            self._thread.join(timeout=5)
            self._thread = None

    def __enter__(self) -> LoopbackHub:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class LoopbackBus(BusABC):
    """python-can bus client of a :class:`LoopbackHub`; ``channel`` is ``"host:port"``."""

    def __init__(
        self,
        channel: str,
        receive_own_messages: bool = False,
        connect_timeout: float = 5.0,
        **kwargs: Any,
    ) -> None:
        host, _, port = str(channel).removeprefix("tcp://").rpartition(":")
        _require_loopback(host)
        try:
            self._sock = socket.create_connection((host, int(port)), timeout=connect_timeout)
        except OSError as exc:
            raise can.CanInitializationError(f"no CAN loopback hub at {channel}: {exc}") from exc
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buf = bytearray()
        try:  # the hub's hello: from here on, every frame sent on the bus reaches us
            while len(self._buf) < len(HELLO):
                chunk = self._sock.recv(1 << 16)
                if not chunk:
                    raise OSError("connection closed")
                self._buf.extend(chunk)
        except OSError as exc:
            self._sock.close()
            raise can.CanInitializationError(f"no CAN loopback hub at {channel}: {exc}") from exc
        if self._buf[: len(HELLO)] != HELLO:
            self._sock.close()
            raise can.CanInitializationError(f"{channel} is not a CAN loopback hub")
        del self._buf[: len(HELLO)]
        self._sock.setblocking(False)
        self._rx: deque[can.Message] = deque()
        self._receive_own = receive_own_messages
        self.channel = str(channel)
        self.channel_info = f"subeps TCP loopback CAN via {host}:{port}"
        super().__init__(channel=channel, receive_own_messages=receive_own_messages, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        record = pack_frame(msg)
        self._send_bytes(record, timeout)
        if self._receive_own:
            self._rx.append(unpack_frame(record, self.channel))

    def send_many(self, msgs: list[can.Message], timeout: float | None = None) -> None:
        """Send ``msgs`` in order as one write: the same records (frames) as one ``send``
        each, but one syscall and one TCP segment, so the hub relays them in one go."""
        records = [pack_frame(m) for m in msgs]
        self._send_bytes(b"".join(records), timeout)
        if self._receive_own:
            self._rx.extend(unpack_frame(r, self.channel) for r in records)

    def take_buffered(self) -> list[can.Message]:
        """Frames already received and buffered (no syscall, no wait), filters applied."""
        if not self._rx:
            return []
        out = [m for m in self._rx if self._matches_filters(m)]
        self._rx.clear()
        return out

    def _send_bytes(self, record: bytes, timeout: float | None) -> None:
        view = memoryview(record)
        while view:
            try:
                view = view[self._sock.send(view) :]
            except BlockingIOError:
                pass
            except OSError as exc:
                raise CanOperationError(f"loopback send failed: {exc}") from exc
            if view and not select.select([], [self._sock], [], timeout)[1]:
                raise CanOperationError("loopback send timed out")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._rx:
            remaining = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            if not self._fill(remaining) and remaining is not None and remaining <= 0.0:
                return None, False
        return self._rx.popleft(), False

    def _fill(self, timeout: float | None) -> bool:
        """Read what the socket has (waiting up to ``timeout``); True if bytes arrived.

        Everything the socket holds comes in one ``recv``; only when it holds nothing does
        the bus wait in ``select`` (so a frame already there costs one syscall, not two).
        """
        data = self._recv_now()
        if data is None:
            if timeout is not None and timeout <= 0:
                return False
            ready, _, _ = select.select([self._sock], [], [], timeout)
            if not ready:
                return False
            data = self._recv_now()
            if data is None:
                return False
        if not data:
            raise CanOperationError("loopback hub closed the connection")
        self._buf.extend(data)
        for record in split_records(self._buf):
            self._rx.append(unpack_frame(record, self.channel))
        return True

    def _recv_now(self) -> bytes | None:
        """Non-blocking read of all the socket holds; None if it holds nothing."""
        try:
            return self._sock.recv(1 << 16)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as exc:
            raise CanOperationError(f"loopback receive failed: {exc}") from exc

    def shutdown(self) -> None:
        if not self._is_shutdown:
            self._sock.close()
        super().shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Run a CAN loopback hub on 127.0.0.1.")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=0)
    args = parser.parse_args(argv)
    hub = LoopbackHub(args.host, args.port)
    print(f"LISTENING {hub.channel}", flush=True)
    try:
        hub.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
