"""Composite cross-section of the rig's track: a rectangular plate with rails glued on top.

Pure functions, SI units. The bending stiffness of the beam model is that of the plate and
the rails bending about one common axis:

* **no composite action** (the rails slip freely on the plate): each part bends about its own
  centroid, ``EI = E_p I_p + n E_r I_r``;
* **full composite action** (perfect bond, plane sections stay plane): the parts bend about the
  modulus-weighted neutral axis of the whole section; by the parallel-axis theorem
  ``EI = E_p I_p + n E_r I_r + E_p A_p (y_p - y_na)^2 + n E_r A_r (y_r - y_na)^2`` with
  ``y_na = (E_p A_p y_p + n E_r A_r y_r) / (E_p A_p + n E_r A_r)``.

Heights are measured upward from the plate mid-plane: ``y_p = 0`` and
``y_r = t/2 + c``, where ``c`` is the height of the rail centroid above the plate's top surface
(half the rail height for a rectangular rail; a parameter, because the rails are not
rectangular and the glue line has a thickness). A partial composite action ``eta`` (0..1)
scales the parallel-axis (transfer) term linearly between the two limits.
"""
from __future__ import annotations

import dataclasses
from typing import Dict


@dataclasses.dataclass(frozen=True)
class SectionResult:
    """Section properties of plate + rails (all SI)."""

    plate_area: float            # m^2
    plate_I: float               # m^4, about the plate's own centroid
    rail_area: float             # m^2, one rail
    rail_I: float                # m^4, one rail about its own centroid
    n_rails: int
    rail_offset: float           # m, rail centroid above the plate mid-plane
    neutral_axis: float          # m, modulus-weighted neutral axis above the plate mid-plane
    EI_plate: float              # N m^2, E_p I_p
    EI_rails: float              # N m^2, n E_r I_r
    EI_none: float               # N m^2, no composite action
    EI_transfer: float           # N m^2, parallel-axis (transfer) term of full composite action
    EI_full: float               # N m^2, full composite action
    composite_action: float      # eta used for EI
    EI: float                    # N m^2, EI_none + eta * EI_transfer
    rhoA_plate: float            # kg/m
    rhoA_rails: float            # kg/m, all rails
    rhoA: float                  # kg/m

    def as_dict(self) -> Dict[str, float]:
        return dataclasses.asdict(self)


def composite_section(*, plate_width: float, plate_thickness: float, plate_E: float,
                      plate_density: float, rail_area: float, rail_I: float, rail_E: float,
                      rail_density: float, rail_centroid_height: float, n_rails: int = 2,
                      composite_action: float = 1.0) -> SectionResult:
    """Bending stiffness and mass per length of plate + ``n_rails`` rails (see module doc)."""
    if not 0.0 <= composite_action <= 1.0:
        raise ValueError(f"composite_action: must be in 0..1, got {composite_action}")
    A_p = plate_width * plate_thickness
    I_p = plate_width * plate_thickness ** 3 / 12.0
    y_r = 0.5 * plate_thickness + rail_centroid_height
    EA_p = plate_E * A_p
    EA_r = n_rails * rail_E * rail_area
    y_na = EA_r * y_r / (EA_p + EA_r)
    EI_plate = plate_E * I_p
    EI_rails = n_rails * rail_E * rail_I
    EI_none = EI_plate + EI_rails
    EI_transfer = EA_p * y_na ** 2 + EA_r * (y_r - y_na) ** 2
    rhoA_p = plate_density * A_p
    rhoA_r = n_rails * rail_density * rail_area
    return SectionResult(
        plate_area=A_p, plate_I=I_p, rail_area=rail_area, rail_I=rail_I, n_rails=n_rails,
        rail_offset=y_r, neutral_axis=y_na, EI_plate=EI_plate, EI_rails=EI_rails,
        EI_none=EI_none, EI_transfer=EI_transfer, EI_full=EI_none + EI_transfer,
        composite_action=composite_action, EI=EI_none + composite_action * EI_transfer,
        rhoA_plate=rhoA_p, rhoA_rails=rhoA_r, rhoA=rhoA_p + rhoA_r)
