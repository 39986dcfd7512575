"""Time-domain simulation of vehicles and populations (`simulate`, `simulate_batch`).

    import jaxrail as jr
    from jaxrail.simulate import simulate, simulate_batch

    sol = simulate(model, jr.track.straight(irregularity=irr), 300 / 3.6, 20.0)
    ay = sol.signal("carbody_front_ay")                 # [m/s^2] at sol.ts
    pop = simulate_batch(model, track, 300 / 3.6, 20.0,
                         where=lambda m: m.params.yaw_damper.damper.damping, values=c_yaw)

See docs/simulate.md.
"""

from jaxrail.simulate.solution import (CONTACT_LOST, INVALID_INPUT, MAX_STEPS, NONFINITE, SOLVER_FAILURE, STATUS,
                                       STEP_SIZE_COLLAPSE, SUCCESS, Solution, status_message)
from jaxrail.simulate.solve import RK4, SOLVERS, WHEEL_RAIL_FIELDS, simulate
from jaxrail.simulate.batch import population_size, simulate_batch, stack
from jaxrail.simulate.constant_speed import ConstantSpeedResult, constant_speed_method, lateral_amplitudes
from jaxrail.simulate.decreasing_speed import (DecreasingSpeedResult, ISEMResult, amplitude_crossing,
                                               decreasing_speed_method, isem, window_amplitude)
from jaxrail.simulate.speed_sweep import SpeedSweep, speed_sweep

__all__ = ["simulate", "simulate_batch", "stack", "population_size", "constant_speed_method",
           "ConstantSpeedResult", "lateral_amplitudes",
           "decreasing_speed_method", "DecreasingSpeedResult", "isem", "ISEMResult", "window_amplitude", "amplitude_crossing",
           "speed_sweep", "SpeedSweep", "Solution",
           "RK4", "SOLVERS", "WHEEL_RAIL_FIELDS", "STATUS", "SUCCESS", "MAX_STEPS",
           "STEP_SIZE_COLLAPSE", "NONFINITE", "CONTACT_LOST", "SOLVER_FAILURE", "INVALID_INPUT", "status_message"]


# `jaxrail.simulate` is both this subpackage and, called, the function `simulate`: the
# package module is made callable, so that ``jr.simulate(model, track, speed, t_final)`` and
# ``jr.simulate.speed_sweep(...)`` / ``jr.simulate.Solution`` both work and no name shadows
# the other (before, ``jr.simulate`` was the function and ``jr.simulate.stack`` failed).
import inspect as _inspect  # noqa: E402
import sys as _sys  # noqa: E402
import types as _types  # noqa: E402


class _CallableModule(_types.ModuleType):
    def __call__(self, *args, **kwargs):
        return simulate(*args, **kwargs)


_sys.modules[__name__].__class__ = _CallableModule
__signature__ = _inspect.signature(simulate)          # inspect/help/IDEs show simulate's arguments
