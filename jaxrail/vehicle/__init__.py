"""Vehicle models: parameters, force elements, equations of motion, state layout.

The preset catalogue is `jaxrail.vehicles`; this package holds the machinery.
"""

from jaxrail.vehicle.idealised import RestrainedBogieModel, SingleWheelsetModel, restrained_bogie, single_wheelset
from jaxrail.vehicle.inputs import RunInputs
from jaxrail.vehicle.layout import StateLayout

__all__ = ["StateLayout", "RunInputs", "SingleWheelsetModel", "RestrainedBogieModel", "single_wheelset",
           "restrained_bogie"]
