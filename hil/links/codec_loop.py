"""A link's codec round trip in one process: an ICD message → the link's bytes → the message.

The in-process runner (:mod:`subeps.hil.loop`) with ``wire="mavlink"`` or ``"can"`` passes every
sensor and actuator frame through this, so its numerics are exactly those of the processes
over that link (float32 on MAVLink, the DBC's scaled integers on CAN) without the sockets.
"""

from __future__ import annotations

from collections.abc import Callable


def codec_pair(wire: str) -> tuple[Callable, Callable]:
    """(plant → firmware, firmware → plant) round-trip functions for ``wire``."""
    if wire == "mavlink":
        from subeps.hil.icd.mavlink_codec import MavlinkCodec
        from subeps.hil.icd.mavlink_wire import MavlinkWire

        def mavlink(src_sys: int, dst_sys: int) -> Callable:
            enc, dec = MavlinkCodec(dst_sys, 1), MavlinkCodec(src_sys, 1)
            tx, rx = MavlinkWire(src_sys, 1), MavlinkWire(dst_sys, 1)

            def through(msg):
                out = None
                for frame in tx.pack(enc.encode(msg)):
                    for m in rx.parse(frame):
                        got = dec.decode(m)
                        out = got if got is not None else out
                return out
            return through

        return mavlink(2, 1), mavlink(1, 2)
    if wire == "can":
        from subeps.hil.icd.can_codec import CanCodec

        def can_link() -> Callable:
            enc, dec = CanCodec(), CanCodec()

            def through(msg):
                out = None
                for frame in enc.encode(msg):
                    got = dec.decode(frame)
                    out = got if got is not None else out
                return out
            return through

        return can_link(), can_link()
    raise ValueError(f"no codec for wire {wire!r} (mavlink, can)")
