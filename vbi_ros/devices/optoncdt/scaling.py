"""Digital value -> distance -> displacement, and error code -> Status, for optoNCDT sensors.

Formulas (manual references in ``/work/shared/notes/hardware-interfaces.md``):

* ILD1402 / ILD1700 family, 14 bit:  x = (d * 1.02 / 16368 - 0.01) * MR, span d = 161 ... 16207,
  error values 16370 (no target) ... 16380 (triggering too fast).
* ILD1420 / ILD1320, 16 bit in an 18 bit word:  x = (d * 1.02 / 65520 - 0.01) * MR,
  span d = 643 ... 64877, error values 262075 ... 262082.
* ILD1401 data protocol of the 1402 (12 bit): the manual (p. 12, 35) only says the data word is
  *cut* from 14 to 12 bits and D12-D13 are 0. **Interpretation (unverified):** the 12-bit word is
  the 14-bit value shifted right by two, d12 = d14 >> 2, so x = (d12 * 1.02 / 4092 - 0.01) * MR
  (4092 = 16368 / 4) with span 40 ... 4051 (= 161 >> 2 ... 16207 >> 2). Error codes become
  16370 >> 2 = 4092 (no target), 16372 and 16374 >> 2 = 4093 (too close *or* too far: the
  distinction is lost, mapped to OUT_OF_RANGE), 16376 and 16378 >> 2 = 4094 (cannot evaluate *or*
  laser off: SENSOR_ERROR), 16380 >> 2 = 4095 (triggering too fast). Everything here is a
  parameter of :data:`FORMAT_ILD1401_12BIT`; build another :class:`DigitalFormat` if a real
  ILD1401 turns out to differ.

x is the distance from the start of the measuring range (SMR) in the unit of MR. This module
works in metres throughout (MR in metres).

Values outside the span that are not an error code (either side of the span, or unknown codes
above it) are reported as ``Status.OUT_OF_RANGE``.

Sign convention (:class:`DisplacementMapping`): the rig's sensors sit *below* the plate and look
up, so the reading x grows when the plate rises. Displacement (metres, upward positive, as
``SampleBlock`` requires) is::

    displacement = sign * (x - zero_distance)
    sign = (+1 if sensor_below else -1) * (+1 if upward_positive else -1)

``zero_distance`` is the reading at the reference (rest) position; ``None`` means the middle of
the measuring range (MR / 2). A sensor mounted above the target (looking down) has
``sensor_below=False``: then displacement_up = zero_distance - x.
"""
from __future__ import annotations

import dataclasses
from typing import Mapping, Optional, Tuple

import numpy as np

from vbi_ros.devices.source import Status


@dataclasses.dataclass(frozen=True)
class DigitalFormat:
    """How one sensor family encodes a distance in a digital word."""

    name: str
    #: word width in bits (14, 12 or 18)
    bits: int
    #: denominator of the scaling formula x = (d * 1.02 / full_scale - 0.01) * MR
    full_scale: float
    #: first and last digital value that is a valid measurement
    span: Tuple[int, int]
    #: digital error values -> status
    error_codes: Mapping[int, Status]

    @property
    def max_value(self) -> int:
        return (1 << self.bits) - 1

    def lsb(self, measuring_range: float) -> float:
        """Distance of one digital step, metres."""
        return measuring_range * 1.02 / self.full_scale

    def code_for(self, status: Status) -> int:
        """The digital error value a sensor sends for ``status`` (first match in the table)."""
        for code, st in sorted(self.error_codes.items()):
            if st == status:
                return code
        raise ValueError(f"{self.name}: no error value for status {Status(status).name}")


ERROR_CODES_14BIT: Mapping[int, Status] = {
    16370: Status.NO_TARGET,
    16372: Status.TOO_CLOSE,
    16374: Status.TOO_FAR,
    16376: Status.CANNOT_EVALUATE,
    16378: Status.LASER_OFF,
    16380: Status.TRIGGER_TOO_FAST,
}

#: *unverified* (see module docstring): 14-bit codes shifted right by two
ERROR_CODES_12BIT: Mapping[int, Status] = {
    4092: Status.NO_TARGET,
    4093: Status.OUT_OF_RANGE,     # 16372 (too close) and 16374 (too far) collapse
    4094: Status.SENSOR_ERROR,     # 16376 (cannot evaluate) and 16378 (laser off) collapse
    4095: Status.TRIGGER_TOO_FAST,
}

#: ILD1420 manual p. 66; 262079 is not listed there and is treated as a generic sensor error
ERROR_CODES_1420: Mapping[int, Status] = {
    262075: Status.DROPOUT,          # data amount too big for the selected baud rate
    262076: Status.NO_TARGET,        # no peak available
    262077: Status.TOO_CLOSE,        # peak before the measuring range
    262078: Status.TOO_FAR,          # peak behind the measuring range
    262079: Status.SENSOR_ERROR,     # not documented
    262080: Status.CANNOT_EVALUATE,  # measurement value cannot be calculated
    262081: Status.CANNOT_EVALUATE,  # peak is too wide
    262082: Status.LASER_OFF,
}

FORMAT_ILD1402_14BIT = DigitalFormat("ILD1402 14 bit", 14, 16368.0, (161, 16207), ERROR_CODES_14BIT)
FORMAT_ILD1401_12BIT = DigitalFormat("ILD1401 12 bit", 12, 16368.0 / 4.0, (161 >> 2, 16207 >> 2),
                                     ERROR_CODES_12BIT)
FORMAT_ILD1420 = DigitalFormat("ILD1420 18 bit", 18, 65520.0, (643, 64877), ERROR_CODES_1420)


def status_of(digital, fmt: DigitalFormat) -> np.ndarray:
    """Status of each raw digital value (uint8 array)."""
    d = np.asarray(digital, dtype=np.int64)
    status = np.full(d.shape, int(Status.OUT_OF_RANGE), dtype=np.uint8)
    lo, hi = fmt.span
    status[(d >= lo) & (d <= hi)] = int(Status.OK)
    for code, st in fmt.error_codes.items():
        status[d == code] = int(st)
    return status


def digital_to_distance(digital, fmt: DigitalFormat,
                        measuring_range: float) -> Tuple[np.ndarray, np.ndarray]:
    """Raw digital values -> (distance from SMR in metres, status). Distance is NaN unless OK."""
    d = np.asarray(digital, dtype=np.int64)
    status = status_of(d, fmt)
    x = (d.astype(float) * 1.02 / fmt.full_scale - 0.01) * float(measuring_range)
    x[status != int(Status.OK)] = np.nan
    return x, status


def distance_to_digital(distance, fmt: DigitalFormat, measuring_range: float) -> np.ndarray:
    """Inverse of the scaling formula, rounded to the nearest step (no range check, int64)."""
    x = np.asarray(distance, dtype=float)
    return np.rint((x / float(measuring_range) + 0.01) * fmt.full_scale / 1.02).astype(np.int64)


def current_to_distance(current_a, measuring_range: float, *, error_level_a: float = 3.75e-3,
                        tolerance_a: float = 0.05e-3) -> Tuple[np.ndarray, np.ndarray]:
    """ILD1402 analog output: x = (I - 4 mA) * MR / 16 mA (p. 31). Currents in amperes.

    Within ``tolerance_a`` of the 3.75 mA error level -> SENSOR_ERROR; outside 4 ... 20 mA
    (by more than ``tolerance_a``) -> OUT_OF_RANGE. Distance NaN unless OK.
    """
    i = np.asarray(current_a, dtype=float)
    x = (i - 4e-3) * float(measuring_range) / 16e-3
    status = np.full(i.shape, int(Status.OK), dtype=np.uint8)
    status[(i < 4e-3 - tolerance_a) | (i > 20e-3 + tolerance_a) | ~np.isfinite(i)] = \
        int(Status.OUT_OF_RANGE)
    status[np.abs(i - error_level_a) <= tolerance_a] = int(Status.SENSOR_ERROR)
    x = np.clip(x, 0.0, float(measuring_range))
    x[status != int(Status.OK)] = np.nan
    return x, status


def output_rate(measuring_rate: float, baudrate: float, bytes_per_value: int,
                bits_per_byte: int = 11) -> float:
    """RS422 output rate of the ILD1402 (p. 28): measuring rate / n, n = int(b*11*MR/BR) + 1.

    The sensor keeps measuring but sends only every n-th value when the line is too slow.
    """
    n = int(bytes_per_value * bits_per_byte * measuring_rate / baudrate) + 1
    return float(measuring_rate) / n


@dataclasses.dataclass(frozen=True)
class DisplacementMapping:
    """Sensor reading (distance from SMR, m) <-> displacement (m); see the module docstring."""

    zero_distance: Optional[float] = None
    sensor_below: bool = True
    upward_positive: bool = True

    @property
    def sign(self) -> float:
        return (1.0 if self.sensor_below else -1.0) * (1.0 if self.upward_positive else -1.0)

    def zero(self, measuring_range: float) -> float:
        return 0.5 * measuring_range if self.zero_distance is None else float(self.zero_distance)

    def to_displacement(self, distance, measuring_range: float):
        return self.sign * (np.asarray(distance, dtype=float) - self.zero(measuring_range))

    def to_distance(self, displacement, measuring_range: float):
        return self.zero(measuring_range) + self.sign * np.asarray(displacement, dtype=float)
