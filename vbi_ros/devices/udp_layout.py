"""Declarative UDP packet layout for a real-time system (dSPACE) streaming samples.

dSPACE has no standard stream format: the real-time model defines the datagram. A layout
describes one datagram as::

    [magic bytes] [sequence counter] [sample 0 fields] ... [sample N-1 fields] [checksum]

every part but the fields optional, all multi-byte numbers in one ``endianness``.

* ``fields``: ordered per-sample fields ``(name, type, scale, offset)``, type one of
  ``u8 u16 u32 i16 i32 f32 f64``; physical value = ``raw * scale + offset`` (SI units).
* ``samples_per_packet`` (N): the field group repeats N times (consecutive samples).
* ``magic``: fixed leading bytes (e.g. ``"VBI1"`` or hex ``"0x56424931"``).
* ``sequence``: counter type ``u16``/``u32``; ``sequence_counts`` = ``packets`` (+1 per
  datagram) or ``samples`` (+N per datagram, the index of the packet's first sample).
  Counters wrap modulo 2**bits.
* ``checksum``: ``crc32`` (zlib/IEEE 802.3, stored as u32), ``sum8`` or ``sum16``
  (byte sum modulo 2**8 / 2**16) over every byte before it.

Example (YAML/dict)::

    endianness: little
    magic: "VB"
    sequence: u32
    samples_per_packet: 10
    checksum: crc32
    fields:
      - {name: d1, type: f32}
      - {name: d2, type: i16, scale: 1.0e-5}
      - {name: speed, type: f64}

``PacketDecoder`` turns datagrams into samples with indices: sample indices follow the
sequence counter (gaps skip indices and add to ``samples_lost``); datagrams of the wrong
size, with a wrong magic or a checksum mismatch are counted and dropped; duplicates and late
(reordered) datagrams are counted and dropped. It never raises on bad bytes. Without a
sequence counter every valid datagram is assumed to follow the previous one (losses cannot
be seen). Without a checksum, a corrupted value or sequence counter cannot be detected:
configure ``crc32`` when the model can compute it.
"""
from __future__ import annotations

import dataclasses
import re
import struct
import zlib
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

FIELD_TYPES: Dict[str, str] = {
    "u8": "B", "u16": "H", "u32": "I", "i16": "h", "i32": "i", "f32": "f", "f64": "d"}
SEQUENCE_TYPES = ("u16", "u32")
CHECKSUMS = {"crc32": "I", "sum8": "B", "sum16": "H"}
ENDIAN = {"little": "<", "big": ">"}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_./-]*$")


@dataclasses.dataclass(frozen=True)
class Field:
    name: str
    type: str
    scale: float = 1.0
    offset: float = 0.0

    @property
    def is_integer(self) -> bool:
        return self.type[0] in "ui"

    def raw_limits(self) -> Tuple[float, float]:
        info = np.iinfo(np.dtype(FIELD_TYPES[self.type]))
        return float(info.min), float(info.max)


def _checksum(kind: str, data: bytes) -> int:
    if kind == "crc32":
        return zlib.crc32(data) & 0xFFFFFFFF
    if kind == "sum8":
        return sum(data) & 0xFF
    return sum(data) & 0xFFFF


@dataclasses.dataclass(frozen=True)
class PacketLayout:
    fields: Tuple[Field, ...]
    endianness: str = "little"
    samples_per_packet: int = 1
    magic: bytes = b""
    sequence: Optional[str] = None
    sequence_counts: str = "packets"
    checksum: Optional[str] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "fields", tuple(self.fields))
        object.__setattr__(self, "magic", bytes(self.magic))
        if not self.fields:
            raise ValueError("layout.fields: at least one field is needed")
        seen = set()
        for i, f in enumerate(self.fields):
            where = f"layout.fields[{i}] {f.name!r}"
            if not isinstance(f.name, str) or not _NAME.match(f.name):
                raise ValueError(f"{where}: name must be an identifier-like string")
            if f.name in seen:
                raise ValueError(f"{where}: duplicate field name")
            seen.add(f.name)
            if not isinstance(f.type, str) or f.type not in FIELD_TYPES:
                raise ValueError(f"{where}: type {f.type!r} is not one of {list(FIELD_TYPES)}")
            for attr in ("scale", "offset"):
                v = getattr(f, attr)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                    raise ValueError(f"{where}: {attr} must be a finite number, got {v!r}")
            if f.scale == 0:
                raise ValueError(f"{where}: scale must not be 0")
        if not isinstance(self.endianness, str) or self.endianness not in ENDIAN:
            raise ValueError(f"layout.endianness: {self.endianness!r} is not 'little' or 'big'")
        n = self.samples_per_packet
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"layout.samples_per_packet: must be an integer >= 1, got {n!r}")
        if self.sequence is not None and (not isinstance(self.sequence, str)
                                          or self.sequence not in SEQUENCE_TYPES):
            raise ValueError(f"layout.sequence: {self.sequence!r} is not one of "
                             f"{list(SEQUENCE_TYPES)} (or absent)")
        if self.sequence_counts not in ("packets", "samples"):
            raise ValueError(f"layout.sequence_counts: {self.sequence_counts!r} is not "
                             "'packets' or 'samples'")
        if self.checksum is not None and (not isinstance(self.checksum, str)
                                          or self.checksum not in CHECKSUMS):
            raise ValueError(f"layout.checksum: {self.checksum!r} is not one of "
                             f"{list(CHECKSUMS)} (or absent)")
        e = ENDIAN[self.endianness]
        fmt = "".join(FIELD_TYPES[f.type] for f in self.fields)
        object.__setattr__(self, "_sample_struct", struct.Struct(e + fmt))
        object.__setattr__(self, "_seq_struct",
                           struct.Struct(e + FIELD_TYPES[self.sequence]) if self.sequence else None)
        object.__setattr__(self, "_ck_struct",
                           struct.Struct(e + CHECKSUMS[self.checksum]) if self.checksum else None)
        object.__setattr__(self, "_dtype", np.dtype(
            [(f"f{i}", e + np.dtype(FIELD_TYPES[f.type]).str[1:])
             for i, f in enumerate(self.fields)]))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, cfg: Mapping[str, Any]) -> "PacketLayout":
        if not isinstance(cfg, Mapping):
            raise ValueError("layout: expected a mapping")
        known = {"fields", "endianness", "samples_per_packet", "magic", "sequence",
                 "sequence_counts", "checksum"}
        unknown = sorted(set(cfg) - known)
        if unknown:
            raise ValueError(f"layout: unknown key(s) {unknown} (allowed: {sorted(known)})")
        raw_fields = cfg.get("fields")
        if not isinstance(raw_fields, Sequence) or isinstance(raw_fields, (str, bytes)):
            raise ValueError("layout.fields: must be a list of {name, type, scale?, offset?}")
        fields = []
        for i, fd in enumerate(raw_fields):
            if not isinstance(fd, Mapping):
                raise ValueError(f"layout.fields[{i}]: expected a mapping, got {fd!r}")
            where = f"layout.fields[{i}] {fd.get('name')!r}"
            extra = sorted(set(fd) - {"name", "type", "scale", "offset"})
            if extra:
                raise ValueError(f"{where}: unknown key(s) {extra}")
            for key in ("name", "type"):
                if key not in fd:
                    raise ValueError(f"{where}: missing '{key}'")
            fields.append(Field(fd["name"], fd["type"], fd.get("scale", 1.0),
                                fd.get("offset", 0.0)))
        return cls(fields=tuple(fields), endianness=cfg.get("endianness", "little"),
                   samples_per_packet=cfg.get("samples_per_packet", 1),
                   magic=_parse_magic(cfg.get("magic", b"")), sequence=cfg.get("sequence"),
                   sequence_counts=cfg.get("sequence_counts", "packets"),
                   checksum=cfg.get("checksum"))

    # ------------------------------------------------------------------------ sizes
    @property
    def names(self) -> List[str]:
        return [f.name for f in self.fields]

    @property
    def sample_size(self) -> int:
        return self._sample_struct.size

    @property
    def header_size(self) -> int:
        return len(self.magic) + (self._seq_struct.size if self._seq_struct else 0)

    @property
    def packet_size(self) -> int:
        ck = self._ck_struct.size if self._ck_struct else 0
        return self.header_size + self.samples_per_packet * self.sample_size + ck

    @property
    def sequence_modulus(self) -> Optional[int]:
        return None if self.sequence is None else 1 << (8 * self._seq_struct.size)

    # --------------------------------------------------------------------- encoding
    def to_raw(self, values: Any) -> List[List[Any]]:
        """Physical (N, n_fields) values -> raw numbers per field (ints rounded, clipped)."""
        v = np.asarray(values, dtype=float)
        if v.shape != (self.samples_per_packet, len(self.fields)):
            raise ValueError(f"values must be ({self.samples_per_packet}, {len(self.fields)}), "
                             f"got {v.shape}")
        cols = []
        for j, f in enumerate(self.fields):
            raw = (v[:, j] - f.offset) / f.scale
            if f.is_integer:
                lo, hi = f.raw_limits()
                raw = np.clip(np.rint(np.nan_to_num(raw, nan=0.0)), lo, hi).astype(np.int64)
            cols.append(raw.tolist())
        return [list(row) for row in zip(*cols)]

    def encode(self, sequence: int, values: Any) -> bytes:
        """One datagram: ``sequence`` (ignored without a counter) and (N, n_fields) values."""
        parts = [self.magic]
        if self._seq_struct is not None:
            parts.append(self._seq_struct.pack(int(sequence) % self.sequence_modulus))
        parts.extend(self._sample_struct.pack(*row) for row in self.to_raw(values))
        body = b"".join(parts)
        if self._ck_struct is not None:
            body += self._ck_struct.pack(_checksum(self.checksum, body))
        return body

    def decode(self, datagram: bytes) -> Tuple[Optional[int], Optional[np.ndarray], str]:
        """``(sequence or None, (N, n_fields) physical values, "")`` or ``(None, None, reason)``.

        reason is ``"size"``, ``"magic"`` or ``"checksum"``. Never raises on bytes.
        """
        data = bytes(datagram)
        if len(data) != self.packet_size:
            return None, None, "size"
        if self.magic and not data.startswith(self.magic):
            return None, None, "magic"
        if self._ck_struct is not None:
            n = self._ck_struct.size
            (stored,) = self._ck_struct.unpack_from(data, len(data) - n)
            if stored != _checksum(self.checksum, data[:-n]):
                return None, None, "checksum"
        seq = None
        if self._seq_struct is not None:
            (seq,) = self._seq_struct.unpack_from(data, len(self.magic))
        raw = np.frombuffer(data, dtype=self._dtype, count=self.samples_per_packet,
                            offset=self.header_size)
        out = np.empty((self.samples_per_packet, len(self.fields)))
        for j, f in enumerate(self.fields):
            out[:, j] = raw[f"f{j}"].astype(float) * f.scale + f.offset
        return seq, out, ""


def _parse_magic(value: Any) -> bytes:
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    if isinstance(value, str):
        if value.lower().startswith("0x"):
            try:
                return bytes.fromhex(value[2:])
            except ValueError:
                raise ValueError(f"layout.magic: {value!r} is not valid hex") from None
        try:
            return value.encode("ascii")
        except UnicodeEncodeError:
            raise ValueError(f"layout.magic: {value!r} is not ASCII") from None
    if isinstance(value, Sequence) and all(isinstance(b, int) and 0 <= b <= 255 for b in value):
        return bytes(value)
    raise ValueError(f"layout.magic: {value!r} must be a string, '0x..' hex or a list of bytes")


@dataclasses.dataclass
class DecodedPacket:
    first_index: int
    values: np.ndarray          # (N, n_fields) physical


class PacketDecoder:
    """Datagrams -> indexed samples, with the counters a driver reports.

    Sample index of a datagram = (unwrapped sequence - first sequence seen) * N when the
    counter counts packets (or the unwrapped difference itself when it counts samples).
    A datagram at or before the last delivered index is a duplicate / late arrival:
    counted in ``packets_late`` and dropped (its samples were already counted lost when the
    gap was seen). A counter that jumps back by more than ``restart_window`` packets is taken
    as a sender restart: the stream is re-anchored right after the last delivered sample
    (``resyncs`` counts these).
    """

    def __init__(self, layout: PacketLayout, restart_window: int = 64) -> None:
        self.layout = layout
        self.restart_window = int(restart_window)
        self.packets_ok = 0
        self.packets_bad = 0
        self.bad_reasons: Dict[str, int] = {}
        self.bytes_dropped = 0
        self.packets_late = 0
        self.samples_lost = 0
        self.resyncs = 0
        self._ext: Optional[int] = None       # unwrapped counter of the last accepted packet
        self._base = 0                        # sample index = (_ext_in_samples) - _base
        self._next_index = 0                  # index after the last delivered sample

    def reset(self) -> None:
        self.__init__(self.layout, self.restart_window)

    def _step(self) -> int:
        return self.layout.samples_per_packet if self.layout.sequence_counts == "packets" else 1

    def feed(self, datagram: bytes) -> Optional[DecodedPacket]:
        """The packet's samples with their first index, or None (bad / duplicate / late)."""
        lay = self.layout
        try:
            seq, values, reason = lay.decode(datagram)
        except Exception:                       # defensive: nothing escapes on bad bytes
            seq, values, reason = None, None, "decode"
        if values is None:
            self.packets_bad += 1
            self.bad_reasons[reason] = self.bad_reasons.get(reason, 0) + 1
            self.bytes_dropped += len(datagram)
            return None
        n = lay.samples_per_packet
        if seq is None:                          # no counter: assume consecutive
            first = self._next_index
        else:
            step = self._step()
            if self._ext is None:
                ext = seq
                self._base = ext * step
            else:
                mod = lay.sequence_modulus
                diff = (seq - self._ext) % mod
                if diff >= mod // 2:
                    diff -= mod
                ext = self._ext + diff
            first = ext * step - self._base
            if first < self._next_index:         # duplicate, late, or a restart
                if (self._next_index - first) > self.restart_window * n:
                    self.resyncs += 1
                    self._base = ext * step - self._next_index
                    first = self._next_index
                else:
                    self.packets_late += 1
                    self.bytes_dropped += len(datagram)
                    return None
            self._ext = ext
        self.samples_lost += first - self._next_index
        self._next_index = first + n
        self.packets_ok += 1
        return DecodedPacket(first, values)
