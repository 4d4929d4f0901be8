"""optoNCDT scaling and status mapping against the manuals' formulas.

Expected distances are hand-computed from x = (d * 1.02 / 16368 - 0.01) * MR (ILD1402/1700) and
x = (d * 1.02 / 65520 - 0.01) * MR (ILD1420), written as decimal literals with 7 significant
digits; the tolerance (relative 1e-6) covers that rounding of the literals, nothing else.
Mid-scale values (8184 = 16368 / 2, 32760 = 65520 / 2) give exactly MR / 2.
"""
import math

import numpy as np
import pytest

from vbi_ros.devices.optoncdt.scaling import (FORMAT_ILD1401_12BIT, FORMAT_ILD1402_14BIT,
                                              FORMAT_ILD1420, DisplacementMapping,
                                              current_to_distance, digital_to_distance,
                                              distance_to_digital, output_rate)
from vbi_ros.devices.source import Status

MR_1402 = 0.050   # ILD1402-50
MR_1420 = 0.010   # ILD1420-10


@pytest.mark.parametrize("digital, expected_m", [
    (161, 1.649560e-6),        # start of the span: (164.22 / 16368 - 0.01) * 0.05
    (2099, 6.040139e-3),       # the manual's ASCII example value
    (8184, 0.025),             # 8184 * 1.02 / 16368 = 0.51 exactly -> MR / 2
    (16207, 4.999835e-2),      # end of the span
])
def test_14bit_formula(digital, expected_m):
    x, st = digital_to_distance([digital], FORMAT_ILD1402_14BIT, MR_1402)
    assert st[0] == Status.OK
    assert math.isclose(x[0], expected_m, rel_tol=1e-6)


@pytest.mark.parametrize("digital, expected_m", [
    (643, 1.007326e-7),        # start of the span
    (32760, 0.005),            # mid-scale -> MR / 2
    (64877, 9.999899e-3),      # end of the span
])
def test_1420_formula(digital, expected_m):
    x, st = digital_to_distance([digital], FORMAT_ILD1420, MR_1420)
    assert st[0] == Status.OK
    assert math.isclose(x[0], expected_m, rel_tol=1e-6)


def test_12bit_interpretation_is_14bit_shifted_by_two():
    # documented, unverified interpretation: d12 = d14 >> 2, so d12 = 2046 <-> d14 = 8184 -> MR/2
    x, st = digital_to_distance([2046, 4051], FORMAT_ILD1401_12BIT, MR_1402)
    assert list(st) == [Status.OK, Status.OK]
    assert math.isclose(x[0], 0.025, rel_tol=1e-12)
    assert math.isclose(x[1], 4.998900e-2, rel_tol=1e-6)   # (4051*1.02/4092 - 0.01) * 0.05


@pytest.mark.parametrize("code, status", [
    (16370, Status.NO_TARGET), (16372, Status.TOO_CLOSE), (16374, Status.TOO_FAR),
    (16376, Status.CANNOT_EVALUATE), (16378, Status.LASER_OFF),
    (16380, Status.TRIGGER_TOO_FAST),
])
def test_14bit_error_codes(code, status):
    x, st = digital_to_distance([code], FORMAT_ILD1402_14BIT, MR_1402)
    assert st[0] == status and np.isnan(x[0])


@pytest.mark.parametrize("code, status", [
    (262075, Status.DROPOUT), (262076, Status.NO_TARGET), (262077, Status.TOO_CLOSE),
    (262078, Status.TOO_FAR), (262079, Status.SENSOR_ERROR), (262080, Status.CANNOT_EVALUATE),
    (262081, Status.CANNOT_EVALUATE), (262082, Status.LASER_OFF),
])
def test_1420_error_codes(code, status):
    x, st = digital_to_distance([code], FORMAT_ILD1420, MR_1420)
    assert st[0] == status and np.isnan(x[0])


def test_12bit_error_codes():
    _, st = digital_to_distance([4092, 4093, 4094, 4095], FORMAT_ILD1401_12BIT, MR_1402)
    assert list(st) == [Status.NO_TARGET, Status.OUT_OF_RANGE, Status.SENSOR_ERROR,
                        Status.TRIGGER_TOO_FAST]


@pytest.mark.parametrize("fmt, codes", [
    (FORMAT_ILD1402_14BIT, [0, 160, 16208, 16369, 16371, 16381, 16383]),
    (FORMAT_ILD1420, [0, 642, 64878, 262074, 262083, 262143]),
    (FORMAT_ILD1401_12BIT, [0, 39, 4052, 4091]),
])
def test_values_beyond_the_span_are_out_of_range(fmt, codes):
    x, st = digital_to_distance(codes, fmt, 0.05)
    assert np.all(st == Status.OUT_OF_RANGE)
    assert np.all(np.isnan(x))


def test_distance_to_digital_hand_values():
    # (x/MR + 0.01) * 16368 / 1.02: MR/2 -> 8184 exactly; 0 -> 160.47 -> 160; MR -> 16207.53
    d = distance_to_digital([0.025, 0.0, 0.05], FORMAT_ILD1402_14BIT, MR_1402)
    assert list(d) == [8184, 160, 16208]
    d = distance_to_digital([0.005], FORMAT_ILD1420, MR_1420)
    assert list(d) == [32760]


def test_analog_current():
    # x = (I - 4 mA) * MR / 16 mA (p. 31); 3.75 mA is the error level
    x, st = current_to_distance([4e-3, 12e-3, 20e-3, 3.75e-3, 2e-3, 22e-3], MR_1402)
    assert list(st[:3]) == [Status.OK] * 3
    assert np.allclose(x[:3], [0.0, 0.025, 0.05], rtol=0, atol=1e-15)
    assert st[3] == Status.SENSOR_ERROR
    assert list(st[4:]) == [Status.OUT_OF_RANGE, Status.OUT_OF_RANGE]
    assert np.all(np.isnan(x[3:]))


@pytest.mark.parametrize("rate, baud, nbytes, expected", [
    (750, 115200, 6, 750.0),            # the manual's example (p. 28): n = int(0.43) + 1 = 1
    (1500, 115200, 2, 1500.0),          # n = int(0.29) + 1 = 1
    (1000, 38400, 6, 500.0),            # n = int(1.72) + 1 = 2
    (1500, 9600, 6, 1500.0 / 11),       # n = int(10.31) + 1 = 11
])
def test_output_rate(rate, baud, nbytes, expected):
    assert math.isclose(output_rate(rate, baud, nbytes), expected, rel_tol=1e-12)


def test_displacement_mapping_signs():
    below_up = DisplacementMapping(zero_distance=0.025)
    # sensor under the plate: the reading grows 5 mm when the plate rises 5 mm
    assert math.isclose(below_up.to_displacement(0.030, MR_1402), 0.005, abs_tol=1e-15)
    above_up = DisplacementMapping(zero_distance=0.025, sensor_below=False)
    assert math.isclose(above_up.to_displacement(0.030, MR_1402), -0.005, abs_tol=1e-15)
    below_down = DisplacementMapping(zero_distance=0.025, upward_positive=False)
    assert math.isclose(below_down.to_displacement(0.030, MR_1402), -0.005, abs_tol=1e-15)
    # default zero: middle of the measuring range
    assert DisplacementMapping().to_displacement(0.025, MR_1402) == 0.0
    for m in (below_up, above_up, below_down, DisplacementMapping()):
        assert math.isclose(m.to_distance(m.to_displacement(0.0123, MR_1402), MR_1402),
                            0.0123, rel_tol=1e-12)
