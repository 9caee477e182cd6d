"""The CAN network of the ACC rig: ``acc.dbc`` and the only codec for it.

The ECU and the vehicle simulator share nothing but this package, so it is the
only place that knows bit positions, scaling, cycle times and the E2E
protection. Everything is read from the DBC; the packing and the CRC come from
cantools, so there is no second copy of the layout to keep in step.

E2E is AUTOSAR profile 2 on every frame: ``CRC`` in byte 0, ``Counter`` in the
low nibble of byte 1. The DataIDList of a message is our choice, derived from
its ``E2EDataID`` attribute ``base``: ``[(base + k) % 256 for k in range(16)]``,
so the counter value ``k`` selects data ID ``base + k``. :meth:`Network.decode`
checks one frame on its own (CRC, DBC ranges); the sequence and the supervision
of an input over time are :mod:`dbc.e2e`'s.
"""

from __future__ import annotations

import enum
import functools
import os
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass

import can
import cantools
from cantools.autosar import compute_profile2_crc
from cantools.database.can.formats.arxml.end_to_end_properties import AutosarEnd2EndProperties
from cantools.database.can.formats.arxml.message_specifics import AutosarMessageSpecifics

from hilbase.errors import UserError

__all__ = [
    "DEFAULT_DBC",
    "Decoded",
    "Integrity",
    "Network",
    "NetworkError",
    "Transmitter",
]

DEFAULT_DBC: pathlib.Path = pathlib.Path(__file__).with_name("acc.dbc")

_CRC = "CRC"
_COUNTER = "Counter"
_FRAME_BYTES = 8  # every frame is 8 bytes, all of it E2E protected


class NetworkError(UserError):
    """The DBC is unusable, or code asked for a message/signal/node it does not define."""


class Integrity(enum.Enum):
    """What one frame on its own says: intact, corrupted, or intact but carrying values outside the DBC."""

    OK = "ok"
    CRC_ERROR = "crc"
    OUT_OF_RANGE = "out-of-range"


@dataclass(frozen=True, slots=True)
class Decoded:
    """One received frame in physical units, with its integrity.

    The values are decoded even when the check failed (for logging; none for a
    frame of the wrong length); use them only when ``ok``, and through an
    :class:`dbc.e2e.InputMonitor` to judge the sequence too.
    """

    name: str
    signals: dict[str, float]  # physical values; CRC and Counter removed
    integrity: Integrity
    counter: int

    @property
    def ok(self) -> bool:
        return self.integrity is Integrity.OK


class _Spec:
    """What encode/decode need per message, computed once at load."""

    __slots__ = ("message", "name", "frame_id", "senders", "defaults", "limits", "tolerance")

    def __init__(self, message: cantools.database.Message, limits: dict[str, tuple[float, float]]) -> None:
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.senders: tuple[str, ...] = tuple(message.senders)
        self.limits = limits  # settable signal -> (min, max); excludes CRC and Counter
        # a bound between two raw steps decodes to the nearer step: half a step either way is still in range
        self.tolerance = {s.name: abs(s.scale) / 2 for s in message.signals if s.name in limits}
        # 0 where the range allows it, else the nearer bound (e.g. a time gap of 0.8..3 s)
        self.defaults: dict[str, float] = {_CRC: 0, _COUNTER: 0}
        for name, (lo, hi) in limits.items():
            self.defaults[name] = min(max(0, lo), hi)


class Network:
    """The DBC database plus what cantools does not keep for us: cycle times, E2E data IDs."""

    db: cantools.database.Database
    names: tuple[str, ...]

    def __init__(self, db: cantools.database.Database, path: str | os.PathLike[str]) -> None:
        """Check ``db`` against what the codec relies on and attach the E2E properties.

        Prefer ``Network.load``; ``path`` is only used in error messages.
        """
        self.db = db
        self._path = str(path)
        if not db.messages:
            raise NetworkError(f"{self._path}: defines no messages")
        self._specs: dict[str, _Spec] = {}
        self._by_id: dict[int, _Spec] = {}
        self._cycle_s: dict[str, float] = {}
        for message in db.messages:
            spec = self._check(message)
            self._specs[spec.name] = spec
            self._by_id[spec.frame_id] = spec
        self.names = tuple(self._specs)
        self._nodes = frozenset(node.name for node in db.nodes)
        # cantools computes the CRC bit-serially in pure Python (~7 us, a third of a SIL run).
        # It is a pure function of the payload, so remember recent results: a repeated payload
        # (same content and counter) costs a dict lookup, and any changed byte is a new key.
        self.crc = functools.lru_cache(maxsize=8192)(self._crc)

    def _crc(self, protected: bytes, name: str) -> int:
        """AUTOSAR E2E profile 2 CRC over bytes 1..7 (``protected``), as cantools computes it."""
        return compute_profile2_crc(b"\x00" + protected, self._specs[name].message)

    @classmethod
    def load(cls, path: str | os.PathLike[str] | None = None) -> Network:
        """Load a DBC strictly (overlapping signals are an error); ``None`` is the packaged ``acc.dbc``.

        Every problem becomes a one-line ``NetworkError`` ``"<path>: <reason>"``
        so the CLIs can print it as is.
        """
        path = DEFAULT_DBC if path is None else path
        try:
            db = cantools.database.load_file(path, database_format="dbc", strict=True)
        except FileNotFoundError:
            raise NetworkError(f"{path}: no such file") from None
        except OSError as e:
            raise NetworkError(f"{path}: cannot read: {e.strerror or e}") from None
        except cantools.database.UnsupportedDatabaseFormatError as e:
            # wraps every parse and strict-check failure; e_dbc is the DBC parser's own complaint
            raise NetworkError(f"{path}: {_first_line(e.e_dbc or e)}") from None
        if not isinstance(db, cantools.database.Database):  # only CDD files give anything else
            raise NetworkError(f"{path}: not a CAN database")
        return cls(db, path)

    def message(self, name: str) -> cantools.database.Message:
        """The cantools message, for layouts and choices; raises ``NetworkError`` if unknown."""
        return self._spec(name).message

    def cycle_time_s(self, name: str) -> float:
        """Transmit period from ``GenMsgCycleTime``, in seconds (what the schedulers and timeouts use)."""
        self._spec(name)
        return self._cycle_s[name]

    def frame_id(self, name: str) -> int:
        """The 11-bit CAN id of ``name``."""
        return self._spec(name).frame_id

    def name_of(self, frame_id: int) -> str | None:
        """The message name for a CAN id, or ``None`` if the network does not define it."""
        spec = self._by_id.get(frame_id)
        return None if spec is None else spec.name

    def transmitter(self, node: str | None = None) -> Transmitter:
        """A fresh sender (counters at 0); with ``node``, it refuses messages that node does not send."""
        return Transmitter(self, node)

    def decode(self, msg: can.Message) -> Decoded | None:
        """Decode and check one frame; ``None`` if its id is not in the network.

        Extended, remote and error frames are never ours (``None``). A frame that
        is not 8 bytes long is a ``CRC_ERROR`` with no signals. A frame whose CRC
        holds but whose raw values decode outside a signal's DBC [min, max] is
        ``OUT_OF_RANGE`` (a sender bug or a forged frame: never clamp and use it).
        """
        spec = self._by_id.get(msg.arbitration_id)
        if spec is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return None
        data = msg.data
        if len(data) != _FRAME_BYTES:
            return Decoded(spec.name, {}, Integrity.CRC_ERROR, data[1] & 0x0F if len(data) > 1 else 0)
        counter = data[1] & 0x0F
        signals = spec.message.decode(data, decode_choices=False, scaling=True)
        del signals[_CRC], signals[_COUNTER]
        if self.crc(bytes(data[1:]), spec.name) != data[0]:
            return Decoded(spec.name, signals, Integrity.CRC_ERROR, counter)  # type: ignore[arg-type]
        for key, (lo, hi) in spec.limits.items():
            value = signals[key]
            if value < lo - spec.tolerance[key] or value > hi + spec.tolerance[key]:
                return Decoded(spec.name, signals, Integrity.OUT_OF_RANGE, counter)  # type: ignore[arg-type]
        return Decoded(spec.name, signals, Integrity.OK, counter)  # type: ignore[arg-type]

    # -- internals ---------------------------------------------------------

    def _spec(self, name: str) -> _Spec:
        try:
            return self._specs[name]
        except KeyError:
            raise NetworkError(
                f"unknown message {name!r} in {self._path}; known: {', '.join(self._specs)}"
            ) from None

    def _check(self, message: cantools.database.Message) -> _Spec:
        """Validate one message, attach its E2E properties and precompute its clamp limits."""
        where = f"{self._path}: message {message.name}"
        if message.is_extended_frame or message.frame_id > 0x7FF:
            raise NetworkError(f"{where}: extended frame id 0x{message.frame_id:x}; only 11-bit ids are supported")
        if message.length != _FRAME_BYTES:
            raise NetworkError(f"{where}: is {message.length} bytes; the E2E layout needs {_FRAME_BYTES}")
        # cantools falls back to the BA_DEF_DEF_ default; acc.dbc's default is 0, meaning "none"
        if message.cycle_time is None or message.cycle_time <= 0:
            raise NetworkError(f'{where}: no BA_ "GenMsgCycleTime" (ms)')
        attribute = message.dbc.attributes.get("E2EDataID") if message.dbc is not None else None
        if attribute is None:
            raise NetworkError(f'{where}: no BA_ "E2EDataID"')
        signals = {signal.name: signal for signal in message.signals}
        # compute_profile2_crc hard-codes these positions (byte 0, low nibble of byte 1)
        for name, start, length in ((_CRC, 0, 8), (_COUNTER, 8, 4)):
            signal = signals.get(name)
            if (
                signal is None
                or (signal.start, signal.length, signal.byte_order, signal.is_signed)
                != (start, length, "little_endian", False)
                or (signal.scale, signal.offset) != (1, 0)
            ):
                raise NetworkError(f"{where}: needs E2E signal {name} at {start}|{length}@1+ (1,0)")

        limits: dict[str, tuple[float, float]] = {}
        for signal in message.signals:
            if signal.name in (_CRC, _COUNTER):
                continue
            limits[signal.name] = _limits(signal, where)

        e2e = AutosarEnd2EndProperties()
        e2e.category = "Profile2"
        e2e.payload_length = _FRAME_BYTES
        e2e.data_ids = [(int(attribute.value) + k) % 256 for k in range(16)]
        specifics = AutosarMessageSpecifics()
        specifics.e2e = e2e
        message.autosar = specifics  # cantools' E2E helpers read message.autosar.e2e

        self._cycle_s[message.name] = message.cycle_time / 1000.0
        return _Spec(message, limits)


class Transmitter:
    """Holds the per-message alive counters of one sending node."""

    def __init__(self, network: Network, node: str | None = None) -> None:
        if node is not None and node not in network._nodes:
            raise NetworkError(
                f"unknown node {node!r} in {network._path}; known: {', '.join(sorted(network._nodes))}"
            )
        self._network = network
        self._node = node
        self._specs = {
            name: spec for name, spec in network._specs.items() if node is None or node in spec.senders
        }
        self._counters = dict.fromkeys(self._specs, 0)

    def encode(self, name: str, signals: Mapping[str, float], timestamp: float = 0.0) -> can.Message:
        """One protected frame of ``name``; advances its counter.

        Missing signals are 0 (or the nearer range bound if 0 is outside
        [min, max]). Values outside [min, max] are clamped to the DBC range, as
        a saturating sensor or actuator interface would; NaN is a ``ValueError``.
        """
        spec = self._specs.get(name)
        if spec is None:
            raise self._refusal(name)
        values = spec.defaults.copy()
        limits = spec.limits
        for key, value in signals.items():
            try:
                lo, hi = limits[key]
            except KeyError:
                raise self._bad_signal(spec, key) from None
            if value < lo:
                value = lo
            elif value > hi:
                value = hi
            elif value != value:
                raise ValueError(f"{name}.{key} is NaN")
            values[key] = value
        counter = self._counters[name]
        self._counters[name] = (counter + 1) & 0x0F
        values[_COUNTER] = counter
        # strict=False: the values are already clamped; cantools' range re-check costs ~half the encode
        payload = bytearray(spec.message.encode(values, scaling=True, strict=False))
        payload[0] = self._network.crc(bytes(payload[1:]), name)
        return can.Message(
            arbitration_id=spec.frame_id,
            data=payload,
            is_extended_id=False,
            timestamp=timestamp,
            dlc=_FRAME_BYTES,
        )

    def _refusal(self, name: str) -> NetworkError:
        network = self._network
        spec = network._spec(name)  # raises for unknown names
        return NetworkError(
            f"node {self._node} does not send {name} (sent by {', '.join(spec.senders)}) in {network._path}"
        )

    def _bad_signal(self, spec: _Spec, key: str) -> NetworkError:
        if key in (_CRC, _COUNTER):
            return NetworkError(f"{spec.name}.{key} is set by the Transmitter (E2E); do not pass it")
        return NetworkError(
            f"unknown signal {key!r} in {spec.name} ({self._network._path}); known: {', '.join(spec.limits)}"
        )


def _limits(signal: cantools.database.Signal, where: str) -> tuple[float, float]:
    """[min, max] of ``signal`` in physical units, checked to fit its raw bits.

    A missing bound falls back to what the bits can carry.
    """
    if signal.is_signed:
        raw_lo, raw_hi = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        raw_lo, raw_hi = 0, (1 << signal.length) - 1
    scale, offset = signal.scale, signal.offset
    ends = sorted((raw_lo * scale + offset, raw_hi * scale + offset))
    lo = ends[0] if signal.minimum is None else signal.minimum
    hi = ends[1] if signal.maximum is None else signal.maximum
    if lo > hi:
        raise NetworkError(f"{where}: signal {signal.name}: minimum {lo} > maximum {hi}")
    for bound in (lo, hi):
        raw = round((bound - offset) / scale)  # what cantools will put on the wire
        if not raw_lo <= raw <= raw_hi:
            raise NetworkError(
                f"{where}: signal {signal.name}: {bound} {signal.unit or ''} needs raw {raw}, "
                f"outside {raw_lo}..{raw_hi} of {signal.length} bits"
            )
    return lo, hi


def _first_line(error: BaseException, limit: int = 160) -> str:
    """cantools/textparser messages can span lines and quote the file; the first line says what is wrong,
    with anything but printable ASCII escaped (a binary file would otherwise print garbage)."""
    lines = str(error).strip().splitlines()
    line = lines[0].strip() if lines else type(error).__name__
    line = "".join(c if c.isprintable() and c.isascii() else ascii(c)[1:-1] for c in line)
    return line if len(line) <= limit else line[:limit] + "..."
