"""Analog-signal conversions: DAQ volts -> SI values with a per-sample status.

Pure, vectorised numpy functions with every parameter explicit, plus three small frozen
configuration classes (one per channel *kind*) that a DAQ source applies to a block of
volts. Nothing here talks to hardware.

Kinds
-----
``current_loop_displacement``
    An optoNCDT analog output (4-20 mA) through a shunt resistor into a voltage input:
    ``I = U / R_shunt``; distance from the start of the measuring range (SMR)
    ``x = (I - 4 mA) * MR / 16 mA`` (ILD1402 manual p. 31: the 16 mA span is 100 % of MR).

    Sign convention (explicit, the messages carry *upward-positive* metres): the optoNCDT's
    distance grows away from the sensor. A sensor **below** the plate looking up sees the
    distance grow when the plate rises, so ``sign=+1`` (the default: the rig's sensors sit
    under the plate); a sensor **above** looking down uses ``sign=-1``. With a reference
    distance ``zero_m`` (the distance at the unloaded, zero-displacement position)::

        displacement_up = sign * (x - zero_m)

    ``sign=-1`` gives ``zero_m - x``, i.e. "offset minus distance".

``vibrometer_velocity``
    A Polytec controller's velocity output: ``v = U * k`` with the range factor ``k`` in
    mm/s/V, returned in m/s (``* 1e-3``), times ``sign`` (+1 when a positive voltage means
    the car moves in the rig's positive direction).

``volts``
    Pass-through (diagnostics, spare inputs), optionally range-checked.

Status rules (defaults and why)
-------------------------------
Current loop, in this order of precedence:

* non-finite input -> ``DROPOUT`` (no reading at all);
* ``|I - 3.75 mA| <= 0.10 mA`` -> ``SENSOR_ERROR``: 3.75 mA is the optoNCDT analog error
  value (no target / cannot evaluate). +-0.10 mA (= +-2.7 % of 3.75 mA) covers a 1 % shunt
  tolerance (+-0.04 mA) plus the DAQ's offset/gain error with margin;
* ``I < 3.90 mA`` or ``I > 20.10 mA`` -> ``OUT_OF_RANGE`` (includes 0 mA, a broken loop).
  +-0.10 mA (0.6 % of the 16 mA span) around 4/20 mA accepts the sensor's end-of-range
  output plus shunt/DAQ tolerances so that good samples at the ends of the range are kept,
  while 3.90 mA stays 0.15 mA above the error level, so a 1 %-off error level (3.79 mA) is
  never read as a valid distance. Samples between 3.90 and 4.00 mA (or 20.00 and 20.10 mA)
  are OK and convert linearly (slightly outside ``[0, MR]``), not clamped.

Vibrometer: non-finite -> ``DROPOUT``; ``|U| >= saturation_v`` -> ``OUT_OF_RANGE``. The
default 9.9 V assumes a +-10 V controller output (set it to the controller's range): a
clipped output sits at the rail, and 1 % below it absorbs the rail's own tolerance and the
DAQ gain error. Volts: non-finite -> ``DROPOUT``; ``|U| >= limit_v`` (if given) ->
``OUT_OF_RANGE``.

Every sample whose status is not OK holds NaN (the SampleBlock contract).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Optional, Tuple, Union

import numpy as np

from .source import Status

MILLIAMP = 1e-3

#: optoNCDT current-loop constants (ILD1402 manual p. 31)
LOOP_ZERO_A = 4.0 * MILLIAMP
LOOP_SPAN_A = 16.0 * MILLIAMP
LOOP_ERROR_A = 3.75 * MILLIAMP

#: default status thresholds (see the module docstring for the justification)
DEFAULT_OK_MIN_A = 3.90 * MILLIAMP
DEFAULT_OK_MAX_A = 20.10 * MILLIAMP
DEFAULT_ERROR_TOL_A = 0.10 * MILLIAMP
DEFAULT_SATURATION_V = 9.9

Converted = Tuple[np.ndarray, np.ndarray]   # (values float64, status uint8), same shape


def _finite_positive(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    return value


def _sign(name: str, value: float) -> int:
    if value not in (1, -1):
        raise ValueError(f"{name} must be +1 or -1, got {value!r}")
    return int(value)


def shunt_current(volts: Any, shunt_ohm: float) -> np.ndarray:
    """Loop current in amperes from the voltage across a shunt: ``I = U / R``."""
    shunt_ohm = _finite_positive("shunt_ohm", shunt_ohm)
    return np.asarray(volts, dtype=float) / shunt_ohm


def loop_current_to_distance(current_a: Any, measuring_range_m: float) -> np.ndarray:
    """Distance from the start of the measuring range: ``x = (I - 4 mA) * MR / 16 mA``.

    No status, no clamping: ``current_loop_displacement`` adds both.
    """
    measuring_range_m = _finite_positive("measuring_range_m", measuring_range_m)
    return (np.asarray(current_a, dtype=float) - LOOP_ZERO_A) * (measuring_range_m / LOOP_SPAN_A)


def current_loop_status(current_a: Any, *,
                        ok_min_a: float = DEFAULT_OK_MIN_A,
                        ok_max_a: float = DEFAULT_OK_MAX_A,
                        error_level_a: float = LOOP_ERROR_A,
                        error_tol_a: float = DEFAULT_ERROR_TOL_A) -> np.ndarray:
    """Per-sample Status of a 4-20 mA reading (rules in the module docstring)."""
    i = np.asarray(current_a, dtype=float)
    status = np.full(i.shape, Status.OK, dtype=np.uint8)
    finite = np.isfinite(i)
    with np.errstate(invalid="ignore"):
        out = finite & ((i < ok_min_a) | (i > ok_max_a))
        err = finite & (np.abs(i - error_level_a) <= error_tol_a)
    status[out] = Status.OUT_OF_RANGE
    status[err] = Status.SENSOR_ERROR
    status[~finite] = Status.DROPOUT
    return status


def current_loop_displacement(current_a: Any, measuring_range_m: float, *,
                              sign: int = 1, zero_m: float = 0.0,
                              ok_min_a: float = DEFAULT_OK_MIN_A,
                              ok_max_a: float = DEFAULT_OK_MAX_A,
                              error_level_a: float = LOOP_ERROR_A,
                              error_tol_a: float = DEFAULT_ERROR_TOL_A) -> Converted:
    """Upward-positive displacement in metres and status from a loop current in amperes.

    ``displacement = sign * ((I - 4 mA) * MR / 16 mA - zero_m)``; non-OK samples are NaN.
    """
    sign = _sign("sign", sign)
    status = current_loop_status(current_a, ok_min_a=ok_min_a, ok_max_a=ok_max_a,
                                 error_level_a=error_level_a, error_tol_a=error_tol_a)
    values = sign * (loop_current_to_distance(current_a, measuring_range_m) - float(zero_m))
    values = np.where(status == Status.OK, values, np.nan)
    return values, status


def vibrometer_velocity(volts: Any, range_factor_mm_s_per_v: float, *, sign: int = 1,
                        saturation_v: float = DEFAULT_SATURATION_V) -> Converted:
    """Velocity in m/s and status from a vibrometer's velocity voltage: ``v = U * k``."""
    k = _finite_positive("range_factor_mm_s_per_v", range_factor_mm_s_per_v)
    sign = _sign("sign", sign)
    saturation_v = _finite_positive("saturation_v", saturation_v)
    u = np.asarray(volts, dtype=float)
    status = np.full(u.shape, Status.OK, dtype=np.uint8)
    finite = np.isfinite(u)
    with np.errstate(invalid="ignore"):
        status[finite & (np.abs(u) >= saturation_v)] = Status.OUT_OF_RANGE
    status[~finite] = Status.DROPOUT
    values = np.where(status == Status.OK, sign * u * (k * 1e-3), np.nan)
    return values, status


def volts_checked(volts: Any, limit_v: Optional[float] = None) -> Converted:
    """Volts unchanged; ``|U| >= limit_v`` -> OUT_OF_RANGE, non-finite -> DROPOUT."""
    u = np.asarray(volts, dtype=float)
    status = np.full(u.shape, Status.OK, dtype=np.uint8)
    finite = np.isfinite(u)
    if limit_v is not None:
        limit_v = _finite_positive("limit_v", limit_v)
        with np.errstate(invalid="ignore"):
            status[finite & (np.abs(u) >= limit_v)] = Status.OUT_OF_RANGE
    status[~finite] = Status.DROPOUT
    return np.where(status == Status.OK, u, np.nan), status


# --------------------------------------------------------------------------- channel kinds

@dataclasses.dataclass(frozen=True)
class CurrentLoopDisplacement:
    """4-20 mA displacement sensor through a shunt (see the module docstring)."""

    shunt_ohm: float
    measuring_range_m: float
    sign: int = 1
    zero_m: float = 0.0
    ok_min_a: float = DEFAULT_OK_MIN_A
    ok_max_a: float = DEFAULT_OK_MAX_A
    error_level_a: float = LOOP_ERROR_A
    error_tol_a: float = DEFAULT_ERROR_TOL_A

    kind = "current_loop_displacement"

    def __post_init__(self) -> None:
        _finite_positive("shunt_ohm", self.shunt_ohm)
        _finite_positive("measuring_range_m", self.measuring_range_m)
        _sign("sign", self.sign)
        if not np.isfinite(self.zero_m):
            raise ValueError(f"zero_m must be finite, got {self.zero_m!r}")
        if not (0 < self.ok_min_a < LOOP_ZERO_A and LOOP_ZERO_A + LOOP_SPAN_A < self.ok_max_a):
            raise ValueError(
                f"ok_min_a={self.ok_min_a} / ok_max_a={self.ok_max_a}: the valid span must "
                "contain 4...20 mA (ok_min_a < 0.004 < 0.020 < ok_max_a)")
        if not (0 <= self.error_tol_a and self.error_level_a + self.error_tol_a < self.ok_min_a):
            raise ValueError(
                f"error band {self.error_level_a} +- {self.error_tol_a} A overlaps the valid "
                f"span starting at ok_min_a={self.ok_min_a} A")

    def convert(self, volts: Any) -> Converted:
        return current_loop_displacement(
            shunt_current(volts, self.shunt_ohm), self.measuring_range_m, sign=self.sign,
            zero_m=self.zero_m, ok_min_a=self.ok_min_a, ok_max_a=self.ok_max_a,
            error_level_a=self.error_level_a, error_tol_a=self.error_tol_a)


@dataclasses.dataclass(frozen=True)
class VibrometerVelocity:
    """Vibrometer velocity voltage with a range factor in mm/s/V -> m/s."""

    range_factor_mm_s_per_v: float
    sign: int = 1
    saturation_v: float = DEFAULT_SATURATION_V

    kind = "vibrometer_velocity"

    def __post_init__(self) -> None:
        _finite_positive("range_factor_mm_s_per_v", self.range_factor_mm_s_per_v)
        _sign("sign", self.sign)
        _finite_positive("saturation_v", self.saturation_v)

    def convert(self, volts: Any) -> Converted:
        return vibrometer_velocity(volts, self.range_factor_mm_s_per_v, sign=self.sign,
                                   saturation_v=self.saturation_v)


@dataclasses.dataclass(frozen=True)
class Volts:
    """Raw volts, optionally flagged OUT_OF_RANGE at ``|U| >= limit_v``."""

    limit_v: Optional[float] = None

    kind = "volts"

    def __post_init__(self) -> None:
        if self.limit_v is not None:
            _finite_positive("limit_v", self.limit_v)

    def convert(self, volts: Any) -> Converted:
        return volts_checked(volts, self.limit_v)


Conversion = Union[CurrentLoopDisplacement, VibrometerVelocity, Volts]
CONVERSION_KINDS = {c.kind: c for c in (CurrentLoopDisplacement, VibrometerVelocity, Volts)}


def conversion_from_dict(cfg: Mapping[str, Any], where: str = "conversion") -> Conversion:
    """Build a conversion from ``{"kind": ..., <parameters>}``; errors name ``where``."""
    if not isinstance(cfg, Mapping):
        raise ValueError(f"{where}: expected a mapping, got {type(cfg).__name__}")
    params = dict(cfg)
    kind = params.pop("kind", None)
    if kind not in CONVERSION_KINDS:
        raise ValueError(f"{where}: kind {kind!r} is not one of {sorted(CONVERSION_KINDS)}")
    cls = CONVERSION_KINDS[kind]
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - names)
    if unknown:
        raise ValueError(f"{where}: unknown parameter(s) {unknown} for kind {kind!r} "
                         f"(allowed: {sorted(names)})")
    try:
        return cls(**params)
    except TypeError as exc:   # missing required parameter
        raise ValueError(f"{where}: {kind}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{where}: {kind}: {exc}") from None
