"""Common bookkeeping of the streaming value decoders (never raise on bad bytes).

A decoder consumes an arbitrary byte stream in arbitrary pieces (``feed``) and returns the raw
digital values of the complete, well-formed frames. Bytes that cannot belong to a well-formed
frame are dropped and counted. Counters:

``frames_ok``
    frames decoded.
``bytes_dropped``
    bytes discarded (garbage, partial frames, frames with invalid content).
``frames_corrupt``
    estimated number of frames destroyed: each contiguous run of dropped bytes that lies between
    two good frames counts ``ceil(run / frame_size)`` (one damaged or lost frame per frame's
    worth of bytes, at least one). Bytes dropped before the first good frame (joining a stream
    in the middle of a frame) count in ``bytes_dropped`` only.

``decode`` also returns, for each value, how many frames are estimated lost right before it
(``lost_before``), so that a source can skip those sample indices at the right place.
Bit errors that keep a frame well formed (a flipped data bit with intact flag bits) cannot be
detected by these formats: there is no checksum.
"""
from __future__ import annotations

from typing import List, Tuple

import numpy as np


class StreamDecoder:
    """Base class: subclasses implement ``_consume`` and call ``_emit`` / ``_drop``."""

    #: bytes per frame on the wire
    frame_size: int = 1

    def __init__(self) -> None:
        self.frames_ok = 0
        self.bytes_dropped = 0
        self.frames_corrupt = 0
        self._run = 0
        self._synced = False
        self._values: List[int] = []
        self._lost: List[int] = []

    # -- subclass helpers ------------------------------------------------------------------
    def _drop(self, n: int) -> None:
        if n > 0:
            self.bytes_dropped += n
            self._run += n

    def _emit(self, value: int) -> None:
        lost = 0
        if self._run:
            if self._synced:
                lost = -(-self._run // self.frame_size)
                self.frames_corrupt += lost
            self._run = 0
        self._synced = True
        self.frames_ok += 1
        self._values.append(value)
        self._lost.append(lost)

    def _consume(self, data: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- public API --------------------------------------------------------------------------
    def decode(self, data: bytes) -> Tuple[np.ndarray, np.ndarray]:
        """Feed bytes; return (raw values int64, frames lost before each value int64)."""
        self._values = []
        self._lost = []
        if data:
            self._consume(bytes(data))
        values = np.asarray(self._values, dtype=np.int64)
        lost = np.asarray(self._lost, dtype=np.int64)
        self._values = []
        self._lost = []
        return values, lost

    def feed(self, data: bytes) -> np.ndarray:
        """Feed bytes; return the raw digital values of the frames completed by them."""
        return self.decode(data)[0]

    @property
    def pending_bytes(self) -> int:
        """Bytes held back as the start of a frame not yet complete."""
        return 0

    def reset(self) -> None:
        """Forget partial frames and counters (as after a reconnect)."""
        self.__init__()  # type: ignore[misc]
