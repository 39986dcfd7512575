"""The vehicle catalogue: presets and idealised validation configurations.

Each function returns a ready-to-use object (parameters or a model); the machinery
lives in `jaxrail.vehicle`.
"""

from jaxrail.vehicle.idealised import restrained_bogie, single_wheelset

__all__ = ["single_wheelset", "restrained_bogie"]
