"""MAVLink 2 over UDP (loopback by default): the HIL link and the operator / GCS link.

One ICD message is sent as one datagram holding its MAVLink frames (e.g. HIL_STATE_QUATERNION
+ SUBEPS_HIL_PLANT for a sensor frame), so multi-part messages arrive whole or not at all.
With ``peer=None`` the link behaves like mavutil's ``udpin``: it answers whoever last sent it a
valid (and, when signing is required, validly signed) frame. With ``pin_peer=True`` it keeps
the first such sender (or the ``peer`` it was given) for good and rejects datagrams from any
other address, counted as ``foreign_sender``: on the unsigned HIL link another local process
cannot take over the actuator or sensor stream.
"""

from __future__ import annotations

import select
import socket
from pathlib import Path

from subeps.hil.icd.generated import subeps_dialect as mav
from subeps.hil.icd.mavlink_codec import MavlinkCodec
from subeps.hil.icd.mavlink_wire import MavlinkWire, SigningConfig
from subeps.hil.icd.messages import IcdMessage
from subeps.hil.links.base import Link
from subeps.hil.links.tlog import TlogWriter

Address = tuple[str, int]
MAX_DATAGRAM = 65535


class MavlinkUdpLink(Link):
    """ICD messages as MAVLink 2 datagrams between ``bind`` and ``peer``.

    ``system_id``/``component_id`` name this end; ``target`` is the system/component that
    commands (OperatorOrder) are addressed to. ``tlog`` records every frame sent and accepted.
    """

    def __init__(
        self,
        bind: Address = ("127.0.0.1", 0),
        peer: Address | None = None,
        system_id: int = 1,
        component_id: int = 1,
        target: tuple[int, int] = (1, 1),
        signing: SigningConfig | None = None,
        tlog: str | Path | TlogWriter | None = None,
        pin_peer: bool = False,
    ) -> None:
        super().__init__()
        self.wire = MavlinkWire(system_id, component_id, signing)
        self.codec = MavlinkCodec(*target)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock.bind(bind)
        self._sock.setblocking(False)
        self.peer = peer
        self._learn_peer = peer is None
        self._pin_peer = pin_peer
        self._owns_tlog = not isinstance(tlog, TlogWriter)
        self.tlog = TlogWriter(tlog) if isinstance(tlog, str | Path) else tlog
        self.codec.rejected = self.wire.rejected  # one counter for wire and codec rejects
        self.stats.rejected = self.wire.rejected
        self.stats.ignored = self.codec.ignored

    @property
    def address(self) -> Address:
        """Local (host, port) the link is bound to."""
        return self._sock.getsockname()

    def send(self, msg: IcdMessage) -> None:
        """Encode ``msg`` and send its frames in one datagram (dropped if no peer yet)."""
        self.send_mavlink(self.codec.encode(msg))
        self.stats.tx += 1

    def send_mavlink(self, msgs: list[mav.MAVLink_message]) -> None:
        """Send raw dialect messages (anything common.xml or subeps.xml defines)."""
        frames = self.wire.pack(msgs)
        self.stats.tx_frames += len(frames)
        if self.tlog is not None:
            for f in frames:
                self.tlog.write(f)
        if self.peer is not None:
            try:
                self._sock.sendto(b"".join(frames), self.peer)
            except OSError:
                self.stats.rejected["tx_error"] += 1

    def _poll(self, timeout_s: float) -> bool:
        if timeout_s > 0:
            ready, _, _ = select.select([self._sock], [], [], timeout_s)
            if not ready:
                return False
        try:
            data, sender = self._sock.recvfrom(MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:  # e.g. ICMP port unreachable reported on a later call
            self.stats.rejected["rx_error"] += 1
            return True
        if self._pin_peer and self.peer is not None and sender != self.peer:
            self.stats.rejected["foreign_sender"] += 1
            return True
        msgs = self.wire.parse(data)
        if msgs and self._learn_peer:
            self.peer = sender
            if self._pin_peer:
                self._learn_peer = False
        for m in msgs:
            self.stats.rx_frames += 1
            if self.tlog is not None:
                self.tlog.write(bytes(m.get_msgbuf()))
            decoded = self.codec.decode(m)
            if decoded is not None:
                self._pending.append(decoded)
        return True

    def close(self) -> None:
        if not self._closed:
            self._sock.close()
            if self.tlog is not None and self._owns_tlog:
                self.tlog.close()
        super().close()
