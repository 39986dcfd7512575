"""The DYTSI "Cooperrider" full car: an independent full-vehicle reference.

DYTSI (DYnamics Train SImulator, D. Bigoni, DTU, LGPL-3) ships a full car — carbody, two
Cooperrider-type bogie frames, four wheelsets, an RSGEO contact table (S1002-type wheel on a
1:40 rail) and Shen-Hedrick-Elkins creep — as ``CooperriderOrthogonalModel`` with the input
files ``inputBifurcation-Cooperrider-{straight,1600m}.xml``.  ``shared/data/peer-dytsi/MODEL.md``
describes its parameters, connection points and equations; section numbers below refer to it.

How the car maps onto `VehicleModel` (first order in the displacements exact; docs/validation.md
lists what differs):

* bodies and inertias §2.1; heights from §2.2: axle r0 = 0.425 m, frame r0 + h1 = 0.5012 m,
  carbody r0 + h1 + h2 = 2.0596 m;
* DYTSI's springs and dampers are single-axis elements between two points (§3); a force along
  one axis depends only on the point coordinates across that axis, so each maps to a
  `VehicleModel` element at one point:
  - primary (per axlebox) kx = k2, ky = k1, kz = k3 at y = +-s1 = +-0.62 m, height 0.425 m
    (the lateral spring's points are at axle height too), no damping (D3 = D4 = D5 = 0);
  - secondary lateral k4 and vertical k5 (per side) in the air-spring element at
    y = +-s3 = +-0.68 m, height 1.1596 m (the lateral spring's height; the vertical spring's
    height does not enter at first order); vertical damper D1 per side there; the two
    lateral dampers D2 as one plain damper 2 D2 at the bogie centre, height 1.1596 m;
  - the longitudinal ("yaw") springs k6 and dampers D6 as Kelvin yaw elements
    (`YawDamper` with ``maxwell=False``) at y = +-1.50 m, height 0.5012 m, length s4;
  - secondary kx = 0 (DYTSI has no longitudinal element at the air springs); no bump stop;
* vertical preloads balance gravity as in DYTSI (secondary Mc g/4, primary
  (Mc + 2 Mb) g/8 = 61.59 kN per spring);
* contact: the RSGEO table with its tabulated patch (`jaxrail.contact.load_rsgeo`), creep
  coefficients a b G C_ij with G = 1.4384e11 Pa, Shen-Hedrick-Elkins saturation with
  mu = 0.15, no spin moment (§4.4-4.5), g = 9.81 m/s^2.

G: DYTSI computes the shear modulus as E/(2(1 - nu)) = 2.1e11/(2 * 0.73) = 1.4384e11 Pa
(``CooperriderOrthogonalModel.cpp:631``), where the textbook relation E/(2(1 + nu)) gives
8.268e10 Pa; its creep coefficients are therefore 1.74 times those of steel.  The car keeps
the peer's value, since that is what a comparison needs.
"""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp

from jaxrail.contact.creep import ShenHedrickElkins
from jaxrail.contact.rsgeo import load_rsgeo
from jaxrail.contact.table import ContactTable
from jaxrail.vehicle.model import VehicleModel
from jaxrail.vehicle.params import (BogieFrame, BumpStop, Carbody, ContactSettings, Damper, PrimarySuspension,
                                    SecondarySuspension, VehicleParams, Wheelset, YawDamper)

__all__ = ["dytsi_cooperrider", "dytsi_cooperrider_params", "DYTSI_SHEAR_MODULUS", "DYTSI_MU",
           "PITCH_INERTIA_OPTIONS"]

#: DYTSI's shear modulus [Pa]: 2.1e11 / (2 (1 - 0.27)), MODEL.md §2.3 (see the module docstring).
DYTSI_SHEAR_MODULUS = 2.1e11 / (2.0 * (1.0 - 0.27))
#: DYTSI's friction coefficient, MODEL.md §2.3.
DYTSI_MU = 0.15
#: Carbody pitch inertia: "peer" = the roll inertia 2.8e5 kg m^2 that DYTSI's pitch equation
#: divides by (MODEL.md §5 quirk 2), "declared" = the declared 5.0e5 kg m^2.
PITCH_INERTIA_OPTIONS = ("peer", "declared")

# MODEL.md §2.2 (the XML parameter block), SI units
_R0, _H1, _H2 = 0.425, 0.0762, 1.5584
_U1, _U2 = 7.5, 1.074
_S1, _S2, _S3, _S4 = 0.62, 0.6584, 0.68, 0.759
_K1, _K2, _K3, _K4, _K5, _K6 = 1.823e6, 3.646e6, 3.646e6, 1.823e5, 3.333e5, 9.0335e5
_D1, _D2, _D6 = 2.0e4, 2.92e4, 1.66669e5
_YAW_ARM = 0.75 + 0.30 + 0.30 + 0.30 / 2        # a + l1 + l2 + l3/2 = 1.50 m


def dytsi_cooperrider_params(*, pitch_inertia: str = "peer") -> VehicleParams:
    """`VehicleParams` of the DYTSI Cooperrider car (MODEL.md §2-3; see the module docstring).

    Args:
        pitch_inertia: ``"peer"`` (default; the carbody pitch inertia DYTSI's equations use,
            2.8e5 kg m^2) or ``"declared"`` (5.0e5 kg m^2).  The frames' inertias are all
            6780 kg m^2 either way.
    """
    if pitch_inertia not in PITCH_INERTIA_OPTIONS:
        raise ValueError(f"dytsi_cooperrider: pitch_inertia must be one of {PITCH_INERTIA_OPTIONS}, "
                         f"got {pitch_inertia!r}")
    h_frame = _R0 + _H1                          # 0.5012 m
    h_car = h_frame + _H2                        # 2.0596 m
    h_lat = h_frame + _S2                        # 1.1596 m: both ends of the secondary lateral spring
    wheelset = Wheelset(mass=1022.0, roll_inertia=678.0, spin_inertia=80.0, yaw_inertia=678.0, radius=_R0)
    frame = BogieFrame(mass=2918.9, roll_inertia=6780.0, pitch_inertia=6780.0, yaw_inertia=6780.0,
                       cg_height=h_frame)
    carbody = Carbody(mass=44388.0, roll_inertia=2.8e5, pitch_inertia=2.8e5 if pitch_inertia == "peer" else 5.0e5,
                      yaw_inertia=5.0e5, cg_height=h_car)
    primary = PrimarySuspension(kx=_K2, ky=_K1, kz=_K3, cx=0.0, cy=0.0,
                                vertical_damper=Damper.linear(0.0, height=_R0), semi_spacing=_S1, height=_R0)
    secondary = SecondarySuspension(
        kx=0.0, ky=_K4, kz=_K5,
        vertical_damper=Damper.linear(_D1, height=h_lat),
        lateral_damper=Damper.linear(2.0 * _D2, height=h_lat),
        bump_stop=BumpStop.linear(1.0, 1.0),     # none in DYTSI: free over +-1 m
        semi_spacing=_S3, height=h_lat, lateral_damper_maxwell=False)
    yaw = YawDamper(damper=Damper.linear(_D6, height=h_frame), semi_spacing=_YAW_ARM, length=_S4, angle=0.0,
                    stiffness=_K6, maxwell=False)
    contact = ContactSettings(shear_modulus=DYTSI_SHEAR_MODULUS, poisson=0.27, young=2.1e11, flange_stiffness=0.0)
    return VehicleParams(wheelset=wheelset, frame=frame, carbody=carbody, primary=primary, secondary=secondary,
                         yaw_damper=yaw, bogie_positions=jnp.array([_U1, -_U1]),
                         axle_positions=jnp.array([_U2, -_U2]), contact=contact, gravity=9.81,
                         name="dytsi_cooperrider")


def dytsi_cooperrider(contact: ContactTable | str | Path, *, pitch_inertia: str = "peer", config: str = "full",
                      spin_moment: bool = False, mu: float = DYTSI_MU,
                      normal_contact: str = "constraint") -> VehicleModel:
    """The DYTSI Cooperrider car as a ready `VehicleModel` (MODEL.md; see the module docstring).

    Args:
        contact: the RSGEO table (a path, e.g. ``shared/data/peer-dytsi/RSGEO_1o40.dat``, read
            with `jaxrail.contact.load_rsgeo`), or a `ContactTable`.  The table is not shipped
            with the package (LGPL-3 data of the DYTSI repository).
        pitch_inertia: see `dytsi_cooperrider_params`.
        config: ``"full"`` (default) or ``"lateral"``, as `VehicleModel`.
        spin_moment: apply the creep spin moment (default False: DYTSI applies none).
        mu: friction coefficient of the Shen-Hedrick-Elkins law (default 0.15, DYTSI's).
        normal_contact: ``"constraint"`` (default; 46 states) or ``"elastic"`` (DYTSI's
            formulation, MODEL.md §4.2: wheelset z and roll free, N = N0 (1 + dq/q0)^1.5;
            54 states), see `VehicleModel`.
    """
    table = contact if isinstance(contact, ContactTable) else load_rsgeo(contact)
    return VehicleModel(dytsi_cooperrider_params(pitch_inertia=pitch_inertia), table, ShenHedrickElkins(mu=mu),
                        config=config, spin_moment=spin_moment, normal_contact=normal_contact)
