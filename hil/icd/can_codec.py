"""Typed ICD messages ⇄ classic CAN frames defined in ``subeps.dbc``, encoded with cantools.

A message spans several 8-byte frames (SensorFrame 8, ActuatorFrame 4, EpsStatus 7), sent in
id order. Every frame carries, besides its scaled signals (names = ICD field names):

- byte 0: CRC-8 SAE J1850 (poly 0x1D, init 0xFF, final xor 0xFF) over the 11-bit frame id as
  two little-endian bytes followed by data bytes 1..7 — the id is in the CRC so a frame
  delivered under the wrong id fails (as AUTOSAR E2E's data id does);
- bits 8..11: rolling counter = ``seq mod 16``. Per frame id it must advance by 1..
  ``max_counter_jump`` (a repeat is a stale/duplicated frame); across the frames of one
  message it is the key that groups them, and the header's full ``seq`` must agree with it.

The hot path packs and unpacks bits with codecs compiled at load time FROM the DBC's signal
objects (start bit, length, byte order, signedness, scale, offset, choices), so the DBC stays
the single source of truth; the result is bit-exact with cantools (tested), which remains the
reference (``CanCodec(fast=False)``) and serves logs and ``cantools decode``. Frames whose layout
the fast path does not cover (big-endian, multiplexed, float signals) fall back to cantools.

Signals with an ``NA`` value (raw minimum of signed, raw maximum of unsigned signals) carry NaN;
other out-of-range values saturate. Rejected frames are counted in ``rejected`` by reason.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from dataclasses import dataclass, fields
from pathlib import Path

import can
import cantools
from cantools.database.can import Message as DbcMessage
from cantools.database.namedsignalvalue import NamedSignalValue

from subeps.hil.icd.messages import (
    ActuatorFrame,
    EpsStatus,
    IcdMessage,
    SensorFrame,
    normalise_validity,
)

DBC_PATH = Path(__file__).resolve().with_name("subeps.dbc")
NA = "NA"
CRC_SIGNAL = "crc"
COUNTER_SIGNAL = "counter"

# ICD type → DBC frames carrying it, in transmission order (header with seq first).
CAN_GROUPS: dict[type, tuple[str, ...]] = {
    SensorFrame: (
        "SNS_HDR",
        "SNS_TIME",
        "SNS_ATT",
        "SNS_RATE",
        "SNS_VEL",
        "SNS_DEPTH",
        "SNS_PLANES",
        "SNS_MBT",
    ),
    ActuatorFrame: ("ACT_HDR", "ACT_TIME", "ACT_PLANES", "ACT_PROP"),
    EpsStatus: ("EPS_HDR", "EPS_TIME", "EPS_MARGIN", "EPS_TRIM", "EPS_REQ", "EPS_CMD",
                "EPS_SOE"),
}
WRAPPED_ANGLES = frozenset({"roll_rad", "yaw_rad"})


@functools.lru_cache(maxsize=4)
def _load_dbc(path: str) -> cantools.database.Database:
    return cantools.database.load_file(path)


def load_dbc(path: str | Path = DBC_PATH) -> cantools.database.Database:
    """The parsed DBC (cached per path; treat it as read-only)."""
    return _load_dbc(str(Path(path).resolve()))


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8 = _crc8_table()


def crc8_j1850(data: bytes | bytearray) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected (check 0x4B)."""
    crc = 0xFF
    for b in data:
        crc = _CRC8[crc ^ b]
    return crc ^ 0xFF


def frame_crc(arbitration_id: int, data: bytes | bytearray) -> int:
    """The ICD's frame CRC: over the id (2 bytes, little endian) and data bytes 1..7."""
    return crc8_j1850(arbitration_id.to_bytes(2, "little") + bytes(data[1:8]))


def wrap_pi(angle: float) -> float:
    """Wrap an angle to [−π, π)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi if math.isfinite(angle) else angle


@dataclass(frozen=True)
class _SignalPlan:
    """How one ICD field becomes a DBC signal value."""

    name: str
    kind: str  # "bool" | "int" | "float"
    lo: float
    hi: float
    has_na: bool
    wrap: bool

    def to_raw(self, value: object) -> object:
        if self.kind != "float":
            v = int(value)  # type: ignore[call-overload]
            return min(max(v, int(self.lo)), int(self.hi))
        v = float(value)  # type: ignore[arg-type]
        if math.isnan(v):
            return NA if self.has_na else 0.0
        if self.wrap:
            v = wrap_pi(v)
        return min(max(v, self.lo), self.hi)


class _FastFrame:
    """One DBC frame compiled to straight-line integer code (little-endian, non-float signals).

    ``encode(msg, counter)`` returns the 8 data bytes with counter and CRC filled in;
    ``decode(data)`` returns ``{field: typed ICD value}`` (NaN for the ``NA`` choice). The code
    is generated from the cantools signal objects once, at load time; every constant in it is
    the ``repr`` of a DBC number, so it rounds and scales exactly as cantools does.
    """

    def __init__(self, frame: DbcMessage, signals: tuple[_SignalPlan, ...]) -> None:
        self.frame_id = frame.frame_id
        by_name = {sig.name: sig for sig in frame.signals}
        counter = by_name[COUNTER_SIGNAL]
        lo_id, hi_id = frame.frame_id.to_bytes(2, "little")
        crc_init = _CRC8[_CRC8[0xFF ^ lo_id] ^ hi_id]  # the id part of the CRC is constant
        enc = [
            "def encode(msg, counter):",
            f"    w = (counter & {(1 << counter.length) - 1}) << {counter.start}",
        ]
        dec = ["def decode(data):", "    w = int.from_bytes(data, 'little')", "    out = {}"]
        for i, plan in enumerate(signals):
            sig = by_name[plan.name]
            identity = sig.scale == 1 and sig.offset == 0
            mask, shift = (1 << sig.length) - 1, sig.start
            scale, offset = repr(sig.scale), repr(sig.offset)
            if identity:
                to_raw = "v"
            elif isinstance(sig.scale, int) and isinstance(sig.offset, int):
                to_raw = f"_scaled_to_raw(v, {scale}, {offset})"
            else:  # cantools LinearConversion
                to_raw = f"round((v - ({offset})) / ({scale}))"
            get = f"msg.{plan.name}"
            if plan.kind != "float":
                lo, hi = int(plan.lo), int(plan.hi)
                enc += [
                    f"    v = int({get})",
                    f"    v = {lo} if v < {lo} else {hi} if v > {hi} else v",
                    f"    w |= ({to_raw} & {mask}) << {shift}",
                ]
            else:
                lo, hi = repr(plan.lo), repr(plan.hi)
                raw = "int(v)" if identity else to_raw
                if plan.has_na:
                    na_raw = sig.conversion.choice_to_number(NA)
                    nan_lines = [f"        w |= {na_raw & mask} << {shift}"]
                else:  # NaN → 0.0, as the cantools path sends it
                    nan_lines = ["        v = 0.0", f"        w |= ({raw} & {mask}) << {shift}"]
                enc += [f"    v = float({get})", "    if v != v:", *nan_lines, "    else:"]
                if plan.wrap:
                    enc.append("        v = _wrap_pi(v)")
                enc += [
                    f"        v = {lo} if v < {lo} else {hi} if v > {hi} else v",
                    f"        w |= ({raw} & {mask}) << {shift}",
                ]
            dec.append(f"    r{i} = (w >> {shift}) & {mask}")
            if sig.is_signed:
                dec.append(f"    if r{i} & {1 << (sig.length - 1)}: r{i} -= {mask + 1}")
            scaled = f"r{i}" if identity else f"r{i} * ({scale}) + ({offset})"
            conv = {"bool": "bool", "int": "int"}.get(plan.kind, "float")
            choices = sorted(int(k) for k in sig.choices) if sig.choices else []
            if choices:
                dec.append(
                    f"    out[{plan.name!r}] = _nan if r{i} in {tuple(choices)!r} "
                    f"else {conv}({scaled})"
                )
            else:
                dec.append(f"    out[{plan.name!r}] = {conv}({scaled})")
        crc = [f"    c = {crc_init}"] + [
            f"    c = _T[c ^ ((w >> {8 * k}) & 255)]" for k in range(1, 8)
        ]
        enc += crc + [
            "    w |= c ^ 255",
            "    return bytearray(w.to_bytes(8, 'little'))",
        ]
        dec.append("    return out")
        crc_fn = ["def crc(data):", "    w = int.from_bytes(data, 'little')"] + crc
        crc_fn.append("    return c ^ 255")
        namespace = {"_T": _CRC8, "_nan": math.nan, "_wrap_pi": wrap_pi,
                     "_scaled_to_raw": _scaled_to_raw}
        source = "\n".join(enc + [""] + dec + [""] + crc_fn) + "\n"
        exec(compile(source, f"<dbc {frame.name}>", "exec"), namespace)  # noqa: S102
        self.source = source
        self.encode = namespace["encode"]
        self.decode = namespace["decode"]
        self.crc = namespace["crc"]

    @staticmethod
    def supports(frame: DbcMessage) -> bool:
        return (
            not frame.is_multiplexed()
            and frame.length == 8
            and all(s.byte_order == "little_endian" and not s.is_float for s in frame.signals)
            and all(
                type(s.conversion).__name__
                in ("IdentityConversion", "LinearConversion", "LinearIntegerConversion",
                    "NamedSignalConversion")
                for s in frame.signals
            )
        )


def _scaled_to_raw(value: float, scale: float, offset: float) -> int:
    """cantools' scaled → raw for integer signals (Linear/LinearInteger conversions)."""
    if isinstance(scale, int) and isinstance(offset, int) and isinstance(value, int):
        q, r = divmod(value - offset, scale)
        return q if r == 0 else round((value - offset) / scale)
    return round((value - offset) / scale)


@dataclass
class _Partial:
    counter: int
    parts: dict[int, dict[str, object]]  # frame id → typed ICD field values


class CanCodec:
    """Encodes ICD messages to CAN frames and reassembles received frames, counting rejects."""

    def __init__(
        self, dbc_path: str | Path = DBC_PATH, max_counter_jump: int = 3, fast: bool = True
    ) -> None:
        if not 1 <= max_counter_jump <= 15:
            raise ValueError("max_counter_jump must be 1..15")
        self.db = load_dbc(dbc_path)
        self.max_counter_jump = max_counter_jump
        self.rejected: Counter[str] = Counter()
        self._frames: dict[type, tuple[DbcMessage, ...]] = {}
        self._plans: dict[type, list[tuple[DbcMessage, tuple[_SignalPlan, ...]]]] = {}
        self._group_of: dict[int, type] = {}
        self._types: dict[type, dict[str, str]] = {}
        for cls, names in CAN_GROUPS.items():
            frames = tuple(self.db.get_message_by_name(n) for n in names)
            self._frames[cls] = frames
            for f in frames:
                self._group_of[f.frame_id] = cls
            self._types[cls] = {f.name: f.type.__name__ if isinstance(f.type, type)
                                else str(f.type) for f in fields(cls)}
            carried = {s.name for f in frames for s in f.signals} - {CRC_SIGNAL, COUNTER_SIGNAL}
            if carried != set(self._types[cls]):
                raise ValueError(f"{dbc_path}: signals of {cls.__name__} do not match its fields")
            self._plans[cls] = [(f, self._plan(f, self._types[cls])) for f in frames]
        self._by_id = {m.frame_id: m for m in self.db.messages}
        # Compiled codecs (None: this frame goes through cantools).
        self.fast = fast
        self._fast_plans: dict[type, list[tuple[DbcMessage, _FastFrame | None]]] = {
            cls: [(f, _FastFrame(f, sigs) if fast and _FastFrame.supports(f) else None)
                  for f, sigs in plans]
            for cls, plans in self._plans.items()
        }
        # Types whose frames are all compiled: encoded without touching cantools at all.
        self._fast_only: dict[type, tuple[_FastFrame, ...]] = {
            cls: tuple(ff for _, ff in plans if ff is not None)
            for cls, plans in self._fast_plans.items()
            if all(ff is not None for _, ff in plans)
        }
        self._fast_by_id = {
            f.frame_id: ff for plans in self._fast_plans.values() for f, ff in plans
            if ff is not None
        }
        self._last_counter: dict[int, int] = {}
        self._partial: dict[type, _Partial] = {}

    def frame_ids(self, cls: type) -> tuple[int, ...]:
        """CAN ids carrying messages of ``cls``, in transmission order."""
        return tuple(f.frame_id for f in self._frames[cls])

    # ---------------------------------------------------------------- encode
    def encode(self, msg: IcdMessage) -> list[can.Message]:
        """The CAN frames of ``msg`` in transmission order."""
        fast_plans = self._fast_plans.get(type(msg))
        if fast_plans is None:
            raise TypeError(f"{type(msg).__name__} is not carried on CAN")
        if isinstance(msg, SensorFrame):
            msg = normalise_validity(msg)
        counter = msg.seq & 0xF
        fast_only = self._fast_only.get(type(msg))
        if fast_only is not None:
            return [
                can.Message(arbitration_id=ff.frame_id, is_extended_id=False,
                            data=ff.encode(msg, counter), check=False)
                for ff in fast_only
            ]
        out = []
        for (frame, signals), (_, ff) in zip(self._plans[type(msg)], fast_plans, strict=True):
            if ff is not None:
                out.append(can.Message(arbitration_id=ff.frame_id, is_extended_id=False,
                                       data=ff.encode(msg, counter), check=False))
                continue
            values: dict[str, object] = {CRC_SIGNAL: 0, COUNTER_SIGNAL: counter}
            for plan in signals:
                values[plan.name] = plan.to_raw(getattr(msg, plan.name))
            # Values are already saturated to the DBC ranges, so cantools need not re-check.
            data = bytearray(frame.encode(values, strict=False))
            data[0] = frame_crc(frame.frame_id, data)
            out.append(can.Message(arbitration_id=frame.frame_id, is_extended_id=False, data=data))
        return out

    @staticmethod
    def _plan(frame: DbcMessage, types: dict[str, str]) -> tuple[_SignalPlan, ...]:
        return tuple(
            _SignalPlan(
                name=sig.name,
                kind=types[sig.name],
                lo=sig.minimum,
                hi=sig.maximum,
                has_na=bool(sig.choices) and NA in sig.choices.values(),
                wrap=sig.name in WRAPPED_ANGLES,
            )
            for sig in frame.signals
            if sig.name not in (CRC_SIGNAL, COUNTER_SIGNAL)
        )

    # ---------------------------------------------------------------- decode
    def decode(self, frame: can.Message) -> IcdMessage | None:
        """Feed one received frame; return an ICD message when its last frame arrived."""
        reason = self._check(frame)
        if reason is not None:
            self.rejected[reason] += 1
            return None
        fid = frame.arbitration_id
        counter = frame.data[1] & 0x0F
        cls = self._group_of.get(fid)
        if cls is None:  # defined in the DBC but part of no ICD message
            self.rejected["unmapped_id"] += 1
            return None
        ff = self._fast_by_id.get(fid)
        if ff is not None:
            signals: dict[str, object] = ff.decode(frame.data)
        else:
            types = self._types[cls]
            raw = self._by_id[fid].decode(bytes(frame.data), decode_choices=True)
            signals = {k: _from_signal(types[k], v) for k, v in raw.items() if k in types}
        partial = self._partial.get(cls)
        if partial is None or partial.counter != counter:
            if partial is not None and partial.parts:
                self.rejected["incomplete"] += 1
            partial = self._partial[cls] = _Partial(counter, {})
        partial.parts[fid] = signals
        if len(partial.parts) < len(self._frames[cls]):
            return None
        del self._partial[cls]
        return self._assemble(cls, counter, partial.parts)

    def _check(self, frame: can.Message) -> str | None:
        if frame.is_error_frame or frame.is_remote_frame:
            return "not_data"
        if frame.is_extended_id or frame.arbitration_id not in self._by_id:
            return "unknown_id"
        data = frame.data
        if frame.dlc != 8 or len(data) != 8 or frame.is_fd:
            return "bad_length"
        ff = self._fast_by_id.get(frame.arbitration_id)
        crc = ff.crc(data) if ff is not None else frame_crc(frame.arbitration_id, data)
        if crc != data[0]:
            return "bad_crc"
        counter = data[1] & 0x0F
        last = self._last_counter.get(frame.arbitration_id)
        if last is not None:
            delta = (counter - last) & 0x0F
            if delta == 0:
                return "counter_repeat"
            self._last_counter[frame.arbitration_id] = counter  # resynchronise
            if delta > self.max_counter_jump:
                return "counter_jump"
        self._last_counter[frame.arbitration_id] = counter
        return None

    def _assemble(
        self, cls: type, counter: int, parts: dict[int, dict[str, object]]
    ) -> IcdMessage | None:
        kwargs: dict[str, object] = {}
        for signals in parts.values():
            kwargs.update(signals)
        if kwargs["seq"] & 0x0F != counter:  # type: ignore[operator]
            self.rejected["counter_mismatch"] += 1
            return None
        msg = cls(**kwargs)
        return normalise_validity(msg) if isinstance(msg, SensorFrame) else msg

    def reset(self) -> None:
        """Forget counters and partial messages (after a deliberate restart of the sender)."""
        self._last_counter.clear()
        self._partial.clear()


def _from_signal(type_name: str, value: object) -> object:
    if isinstance(value, NamedSignalValue):
        return math.nan
    if type_name == "bool":
        return bool(value)
    if type_name == "int":
        return int(value)  # type: ignore[call-overload]
    return float(value)  # type: ignore[arg-type]


__all__ = [
    "CAN_GROUPS",
    "DBC_PATH",
    "CanCodec",
    "crc8_j1850",
    "frame_crc",
    "load_dbc",
    "wrap_pi",
]
