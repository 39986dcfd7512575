"""The vehicle catalogue: presets and idealised validation configurations.

* `high_speed_car`, `manchester_vehicle1`, `coco_locomotive`, `bobo_locomotive` return
  `jaxrail.vehicle.VehicleParams` (documented sources in `jaxrail.vehicle.presets`);
  `default_contact(params)` builds their standard S1002/UIC60 contact table.
* `single_wheelset`, `restrained_bogie` return ready models of REFERENCES.md §5.2–5.3.
* `dytsi_cooperrider` returns the DYTSI Cooperrider full car (an independent code's vehicle,
  shared/data/peer-dytsi/MODEL.md) on its RSGEO table; `dytsi_cooperrider_params` its
  `VehicleParams`.

The machinery lives in `jaxrail.vehicle`.
"""

from jaxrail.vehicle.dytsi import dytsi_cooperrider, dytsi_cooperrider_params
from jaxrail.vehicle.idealised import restrained_bogie, single_wheelset
from jaxrail.vehicle.presets import bobo_locomotive, coco_locomotive, default_contact, high_speed_car, manchester_vehicle1

__all__ = ["high_speed_car", "manchester_vehicle1", "coco_locomotive", "bobo_locomotive", "default_contact",
           "single_wheelset", "restrained_bogie", "dytsi_cooperrider", "dytsi_cooperrider_params"]
