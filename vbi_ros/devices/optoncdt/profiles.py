"""Per protocol / output format facts shared by the serial source and the emulator."""
from __future__ import annotations

import dataclasses
from typing import Callable, Tuple

import numpy as np

from vbi_ros.devices.optoncdt import commands_1401, commands_1402, commands_1420
from vbi_ros.devices.optoncdt.ascii_value import AsciiValueDecoder, encode_ascii
from vbi_ros.devices.optoncdt.framing import StreamDecoder
from vbi_ros.devices.optoncdt.ild1402_binary import Binary2ByteDecoder, encode_binary
from vbi_ros.devices.optoncdt.ild1420 import Ild1420Decoder, encode_ild1420
from vbi_ros.devices.optoncdt.scaling import (FORMAT_ILD1401_12BIT, FORMAT_ILD1402_14BIT,
                                              FORMAT_ILD1420, DigitalFormat, output_rate)

#: protocol names accepted everywhere
PROTOCOLS = ("ILD1402", "ILD1401", "ILD1420", "ILD1320")
OUTPUT_FORMATS = ("binary", "ascii")


@dataclasses.dataclass(frozen=True)
class Profile:
    protocol: str
    output_format: str
    fmt: DigitalFormat
    frame_size: int
    default_baudrate: int
    default_rate: float
    rates: Tuple[float, ...]
    make_decoder: Callable[[], StreamDecoder]
    encode: Callable[[np.ndarray], bytes]

    def sample_rate(self, measuring_rate: float, baudrate: float) -> float:
        """Values per second on the wire (ILD140x: reduced when the baud rate is too low)."""
        if self.protocol in ("ILD1402", "ILD1401"):
            return output_rate(measuring_rate, baudrate, self.frame_size)
        return float(measuring_rate)

    def check_rate(self, rate: float) -> float:
        for r in self.rates:
            if abs(float(r) - float(rate)) < 1e-9:
                return float(r)
        raise ValueError(f"{self.protocol}: measuring rate {rate} Hz not supported "
                         f"(one of {list(self.rates)})")


def profile(protocol: str, output_format: str = "binary") -> Profile:
    """The :class:`Profile` of ``protocol`` ("ILD1402", "ILD1401", "ILD1420", "ILD1320")."""
    protocol = str(protocol).upper()
    output_format = str(output_format).lower()
    if protocol not in PROTOCOLS:
        raise ValueError(f"optoNCDT protocol {protocol!r} unknown (one of {PROTOCOLS})")
    if output_format not in OUTPUT_FORMATS:
        raise ValueError(f"optoNCDT output format {output_format!r} unknown "
                         f"(one of {OUTPUT_FORMATS})")
    if protocol != "ILD1402" and output_format != "binary":
        raise ValueError(f"{protocol}: only binary output is supported")
    if protocol == "ILD1402":
        rates = tuple(sorted(commands_1402.SCANRATE_CODES, reverse=True))
        if output_format == "ascii":
            return Profile(protocol, output_format, FORMAT_ILD1402_14BIT, 6, 115200, 1500.0,
                           rates, lambda: AsciiValueDecoder(FORMAT_ILD1402_14BIT.max_value),
                           encode_ascii)
        return Profile(protocol, output_format, FORMAT_ILD1402_14BIT, 2, 115200, 1500.0, rates,
                       lambda: Binary2ByteDecoder(14), lambda v: encode_binary(v, 14))
    if protocol == "ILD1401":
        return Profile(protocol, output_format, FORMAT_ILD1401_12BIT, 2,
                       commands_1401.FIXED_BAUDRATE, commands_1401.FIXED_RATE_HZ,
                       (commands_1401.FIXED_RATE_HZ,), lambda: Binary2ByteDecoder(12),
                       lambda v: encode_binary(v, 12))
    rates = commands_1420.MEASRATES_HZ_1420 if protocol == "ILD1420" \
        else commands_1420.MEASRATES_HZ_1320
    return Profile(protocol, output_format, FORMAT_ILD1420, 3,
                   commands_1420.DEFAULT_BAUDRATE_1420, 1000.0, rates,
                   lambda: Ild1420Decoder(), encode_ild1420)
