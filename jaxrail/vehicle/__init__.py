"""Vehicle models: parameters, force elements, equations of motion, state layout.

The preset catalogue is `jaxrail.vehicles`; this package holds the machinery::

    params.py     VehicleParams and its parts (eqx pytrees), design formulas, TOML I/O
    elements.py   force laws (bilinear dampers, dead bands, progressive stops, rotations)
    model.py      VehicleModel: rhs(t, x, args), signals, wheel/rail forces, energy
    idealised.py  single suspended wheelset / restrained bogie (analytic references)
    presets.py    documented parameter sets
    layout.py     StateLayout (named states);  inputs.py  RunInputs (speed, track)
"""

from jaxrail.vehicle.idealised import RestrainedBogieModel, SingleWheelsetModel, restrained_bogie, single_wheelset
from jaxrail.vehicle.inputs import RunInputs
from jaxrail.vehicle.layout import StateLayout
from jaxrail.vehicle.model import CONFIGS, VehicleModel, WheelRailState
from jaxrail.vehicle.params import (YAW_DAMPER_LAYOUT_COEFFICIENTS, YAW_DAMPER_LAYOUTS, BogieFrame, BumpStop,
                                    Carbody, ContactSettings, Damper,
                                    PrimarySuspension, SecondarySuspension, Smoothing, VehicleParams, Wheelset,
                                    YawDamper, joint_stiffness_for_series, load_vehicle, save_vehicle,
                                    series_stiffness, yaw_lateral_damping_ratio, yaw_stiffness)

__all__ = ["StateLayout", "RunInputs", "SingleWheelsetModel", "RestrainedBogieModel", "single_wheelset",
           "restrained_bogie", "VehicleModel", "WheelRailState", "CONFIGS", "VehicleParams", "Wheelset",
           "BogieFrame", "Carbody", "PrimarySuspension", "SecondarySuspension", "Damper", "BumpStop", "YawDamper",
           "ContactSettings", "Smoothing", "YAW_DAMPER_LAYOUTS", "YAW_DAMPER_LAYOUT_COEFFICIENTS", "series_stiffness",
           "joint_stiffness_for_series",
           "yaw_lateral_damping_ratio", "yaw_stiffness", "load_vehicle", "save_vehicle"]
