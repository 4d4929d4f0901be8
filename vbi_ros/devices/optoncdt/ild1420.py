"""ILD1420 / ILD1320 RS422 value format (ILD1420 manual p. 84): three bytes per value.

Sent L, M, H; the two most significant bits of each byte are flags::

    L-Byte  0 0 D5  D4  D3  D2  D1  D0
    M-Byte  0 1 D11 D10 D9  D8  D7  D6
    H-Byte  1 a D17 D16 D15 D14 D13 D12

Distances use 16 bits, error values 18 bits (262075 ... 262082). The manual marks the first
output value of a block against *additional* output values (intensity, counter, ...) in the H
byte; its text says "bit 7" but bit 7 is the H flag. **Interpretation (unverified):** bit 6 of
the H byte (``a`` above) is 0 for the first output value and 1 for additional values. This
package supports distance-only output: with ``accept_additional=False`` (default) an H byte with
``a = 1`` is treated as corrupt; with ``accept_additional=True`` additional values are skipped
and counted in ``values_additional``.
"""
from __future__ import annotations

from typing import Iterable, List

import numpy as np

from vbi_ros.devices.optoncdt.framing import StreamDecoder

MAX_VALUE = (1 << 18) - 1


def encode_ild1420(values: Iterable[int], additional: bool = False) -> bytes:
    """Raw 18-bit values -> wire bytes (L, M, H per value)."""
    v = np.asarray(list(values) if not isinstance(values, np.ndarray) else values,
                   dtype=np.int64).ravel()
    if v.size and (v.min() < 0 or v.max() > MAX_VALUE):
        raise ValueError(f"encode_ild1420: values must be in 0 ... {MAX_VALUE}")
    out = np.empty(3 * v.size, dtype=np.uint8)
    out[0::3] = v & 0x3F
    out[1::3] = 0x40 | ((v >> 6) & 0x3F)
    out[2::3] = (0xC0 if additional else 0x80) | ((v >> 12) & 0x3F)
    return out.tobytes()


class Ild1420Decoder(StreamDecoder):
    """Streaming decoder of the 3-byte format; resynchronises on the flag bits."""

    frame_size = 3

    def __init__(self, accept_additional: bool = False) -> None:
        self.accept_additional = bool(accept_additional)
        super().__init__()
        self.values_additional = 0
        self._part: List[int] = []

    def _consume(self, data: bytes) -> None:
        part = self._part
        for b in data:
            kind = b >> 6
            if kind == 0:                          # L byte starts a frame
                if part:
                    self._drop(len(part))
                part = [b]
            elif kind == 1:                        # M byte must follow an L byte
                if len(part) == 1:
                    part.append(b)
                else:
                    self._drop(len(part) + 1)
                    part = []
            else:                                  # H byte must follow L, M
                if len(part) != 2:
                    self._drop(len(part) + 1)
                    part = []
                    continue
                value = (part[0] & 0x3F) | ((part[1] & 0x3F) << 6) | ((b & 0x3F) << 12)
                part = []
                if kind == 2:
                    self._emit(value)
                elif self.accept_additional:
                    self.values_additional += 1
                else:
                    self._drop(3)
        self._part = part

    @property
    def pending_bytes(self) -> int:
        return len(self._part)

    def reset(self) -> None:
        accept = self.accept_additional
        self.__init__(accept)
