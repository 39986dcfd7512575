"""Wheel/rail contact: profiles, contact geometry, equivalent conicity, normal contact and creep.

Layering inside the package (imports point downward only)::

    geometry.py (contact search), rsgeo.py (RSGEO tables) -> table.py (ContactTable) -> _spline
    conicity.py (EN 15302 etc.), inversion.py -> table.py, geometry.py
    creep.py, fastsim.py, patch.py (tabulate_patch) -> kalker.py, hertz.py
    wear.py, standard_profiles.py, profile_io.py -> profile.py (Profile)
"""

from jaxrail.contact.conicity import (CLASS_INVALID, CONICITY_CLASSES, ConicityCharacteristics, ConicityDetails,
                                      characterise, conicity_class, conicity_details, conicity_function, conicity_slope,
                                      equivalent_conicity, negative_slope, nominal_conicity)
from jaxrail.contact.creep import (CreepForces, CreepLaw, Fastsim, KalkerLinear, Polach, ShenHedrickElkins,
                                   VermeulenJohnson)
from jaxrail.contact.geometry import geometry
from jaxrail.contact.hertz import HertzContact, elliptic_integrals, hertz_coefficients, hertz_ellipse
from jaxrail.contact.kalker import creep_coefficients, kalker_coefficients
from jaxrail.contact.profile import Profile
from jaxrail.contact.profile_io import load_profile, mbench_s1002, mbench_uic60, save_profile_csv
from jaxrail.contact.standard_profiles import e1_60, s1002, uic60
from jaxrail.contact.patch import tabulate_patch
from jaxrail.contact.rsgeo import load_rsgeo
from jaxrail.contact.table import ContactPatch, ContactPoint, ContactTable, PatchPoint
from jaxrail.contact.wear import hollow_metrics, hollow_wear, hollow_wear_series, perturb

__all__ = [
    "Profile", "s1002", "uic60", "e1_60", "load_profile", "save_profile_csv", "mbench_s1002", "mbench_uic60",
    "hollow_wear", "perturb", "hollow_metrics", "hollow_wear_series",
    "geometry", "ContactTable", "ContactPoint", "ContactPatch", "PatchPoint", "load_rsgeo", "tabulate_patch",
    "equivalent_conicity", "conicity_function", "nominal_conicity", "conicity_details", "ConicityDetails",
    "characterise", "ConicityCharacteristics", "conicity_class", "CONICITY_CLASSES", "CLASS_INVALID", "conicity_slope",
    "negative_slope",
    "hertz_ellipse", "hertz_coefficients", "HertzContact", "elliptic_integrals",
    "kalker_coefficients", "creep_coefficients",
    "CreepForces", "CreepLaw", "KalkerLinear", "ShenHedrickElkins", "Polach", "VermeulenJohnson", "Fastsim",
]
