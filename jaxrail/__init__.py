"""jaxrail — differentiable railway vehicle dynamics in JAX.

Importing jaxrail enables float64 in JAX (set ``JAXRAIL_X64=0`` beforehand to
opt out).  Units are SI everywhere inside the library; see
``docs/conventions.md`` for axes and sign conventions.
"""

from jaxrail._config import configure as _configure

_configure()

from jaxrail import contact  # noqa: E402
from jaxrail import track, vehicle, vehicles  # noqa: E402
from jaxrail.vehicle.model import VehicleModel  # noqa: E402
from jaxrail import metrics, stability  # noqa: E402
from jaxrail import design  # noqa: E402
from jaxrail import simulate  # noqa: E402  (the subpackage; calling it runs `jaxrail.simulate.simulate`)
from jaxrail.simulate import Solution, simulate_batch, stack  # noqa: E402

__all__ = ["contact", "track", "vehicle", "vehicles", "VehicleModel", "stability", "metrics", "design", "simulate",
           "simulate_batch", "stack", "Solution"]
__version__ = "0.1.0"
