"""MAVLink 2 framing for one endpoint: pack outgoing messages, parse received bytes, sign.

Parsing never raises: garbage, truncated frames, bad CRCs, unknown message ids and signature
failures are dropped and counted in ``rejected`` by reason, and the parser resynchronises on
the next frame. Input is handled per datagram (UDP keeps frame boundaries), so a broken frame
cannot swallow the start of the next datagram.

Signing (MAVLink 2, https://mavlink.io/en/guide/message_signing.html) uses pymavlink to sign
outgoing frames, but verifies incoming ones here so that rejects are told apart
(``unsigned`` / ``bad_signature`` / ``replay``) and so that a forged frame cannot advance a
stream's timestamp (pymavlink's own check stores the timestamp before it checks the hash).
"""

from __future__ import annotations

import hashlib
import hmac
import io
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from subeps.hil.icd.generated import subeps_dialect as mav

MSG = mav.MAVLink_message
SIGNING_EPOCH_S = 1420070400  # 2015-01-01T00:00:00Z, MAVLink signing timestamp origin
NEW_STREAM_MAX_AGE = 60 * 100_000  # 60 s in 10 µs units, as in the MAVLink spec


def signing_timestamp_now() -> int:
    """Current MAVLink signing timestamp: 10 µs units since 2015-01-01 UTC."""
    return (time.time_ns() // 10_000) - SIGNING_EPOCH_S * 100_000


def passphrase_key(passphrase: str) -> bytes:
    """32-byte key from a passphrase, as MAVProxy's ``signing setup PASSPHRASE`` derives it."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(path: str | Path) -> bytes:
    """Read a signing key file: 64 hex digits (one line) or exactly 32 raw bytes."""
    data = Path(path).read_bytes()
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == 32:
        return data
    raise ValueError(f"{path}: expected 64 hex digits or 32 raw bytes, got {len(data)} bytes")


@dataclass(frozen=True)
class SigningConfig:
    """Signing setup of one endpoint.

    ``require_signed``: drop unsigned frames (except message ids in ``allow_unsigned``) and any
    frame whose signature or timestamp fails. ``sign_outgoing``: sign what this end sends.
    """

    key: bytes
    link_id: int = 0
    sign_outgoing: bool = True
    require_signed: bool = True
    allow_unsigned: frozenset[int] = field(default_factory=frozenset)

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise ValueError("MAVLink signing keys are 32 bytes")
        if not 0 <= self.link_id <= 255:
            raise ValueError("link_id must fit in one byte")

    @classmethod
    def from_key_file(cls, path: str | Path, **kwargs: object) -> SigningConfig:
        return cls(key=load_key(path), **kwargs)  # type: ignore[arg-type]


class _Sink(io.RawIOBase):
    """File-like object pymavlink writes packed frames into."""

    def __init__(self) -> None:
        super().__init__()
        self.frames: list[bytes] = []

    def write(self, b) -> int:  # type: ignore[override]
        self.frames.append(bytes(b))
        return len(b)


_REASONS = (
    ("Bad prefix", "garbage"),
    ("invalid MAVLink CRC", "bad_crc"),
    ("invalid MAVLink message length", "bad_length"),
    ("invalid incompat_flags", "bad_header"),
)


class MavlinkWire:
    """Packs and parses MAVLink 2 frames of the subeps dialect for one system/component."""

    def __init__(
        self, system_id: int = 1, component_id: int = 1, signing: SigningConfig | None = None
    ) -> None:
        self.signing = signing
        self._sink = _Sink()
        self._tx = mav.MAVLink(self._sink, srcSystem=system_id, srcComponent=component_id)
        if signing is not None and signing.sign_outgoing:
            self._tx.signing.secret_key = signing.key
            self._tx.signing.link_id = signing.link_id
            self._tx.signing.sign_outgoing = True
        self._rx = mav.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._rx.robust_parsing = True
        self._stream_ts: dict[tuple[int, int, int], int] = {}
        self.rejected: Counter[str] = Counter()
        self.tx_frames = 0
        self.rx_frames = 0

    @property
    def system_id(self) -> int:
        return self._tx.srcSystem

    def pack(self, msgs: Iterable[MSG]) -> list[bytes]:
        """Frame each message (sequence number, CRC, signature); one bytes object per frame."""
        sink = self._sink
        sink.frames.clear()
        for m in msgs:
            if self._tx.signing.sign_outgoing:
                # Track wall time so a restarted receiver does not see a stale new stream.
                ts = self._tx.signing.timestamp
                self._tx.signing.timestamp = max(ts, signing_timestamp_now())
            self._tx.send(m)
        self.tx_frames += len(sink.frames)
        return list(sink.frames)

    def parse(self, data: bytes) -> list[MSG]:
        """Accepted messages in one datagram (or stream chunk); everything else is counted."""
        out: list[MSG] = []
        try:
            parsed = self._rx.parse_buffer(data) or []
        except Exception:  # pymavlink raises assorted errors on hostile input
            parsed = []
            self.rejected["parse_error"] += 1
        for m in parsed:
            reason = self._classify(m)
            if reason is None:
                out.append(m)
            else:
                self.rejected[reason] += 1
        if self._rx.buf_len() > 0:
            self.rejected["truncated"] += 1
        self._reset_parser()
        self.rx_frames += len(out)
        return out

    def _reset_parser(self) -> None:
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mav.HEADER_LEN_V1 + 2

    def _classify(self, m: MSG) -> str | None:
        if isinstance(m, mav.MAVLink_bad_data):
            text = str(m.reason)
            return next((r for prefix, r in _REASONS if text.startswith(prefix)), "parse_error")
        if isinstance(m, mav.MAVLink_unknown):
            return "unknown_id"
        if self.signing is not None and self.signing.require_signed:
            return self._check_signature(m)
        return None

    def _check_signature(self, m: MSG) -> str | None:
        buf = bytes(m.get_msgbuf())
        signed = m._header.incompat_flags & mav.MAVLINK_IFLAG_SIGNED
        if not signed or len(buf) < mav.MAVLINK_SIGNATURE_BLOCK_LEN + mav.HEADER_LEN_V2:
            return None if m.get_msgId() in self.signing.allow_unsigned else "unsigned"
        expected = hashlib.sha256(self.signing.key + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, buf[-6:]):
            return "bad_signature"
        link_id = buf[-13]
        timestamp = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, m.get_srcSystem(), m.get_srcComponent())
        last = self._stream_ts.get(stream)
        if last is None:
            if timestamp + NEW_STREAM_MAX_AGE < signing_timestamp_now():
                return "replay"
        elif timestamp <= last:
            return "replay"
        self._stream_ts[stream] = timestamp
        return None


__all__ = [
    "MavlinkWire",
    "SigningConfig",
    "load_key",
    "passphrase_key",
    "signing_timestamp_now",
]
