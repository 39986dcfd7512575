"""Nonlinear stability: periodic orbits, continuation, folds, bifurcation diagrams and
nonlinear critical speeds (docs/nonlinear.md)."""

from jaxrail.stability.nonlinear.field import Field, FunctionField, ParameterField, SpeedField, as_field
from jaxrail.stability.nonlinear.hopf import HopfPoint, first_lyapunov_coefficient, hopf_cycle_guess, hopf_point
from jaxrail.stability.nonlinear.shooting import (ORBIT_CONVERGED, ORBIT_NONFINITE, ORBIT_NOT_CONVERGED,
                                                  ORBIT_STATUS, ORBIT_TRIVIAL, PeriodicOrbit, floquet, flow,
                                                  guess_from_trajectory, orbit_trajectory, periodic_orbit)

__all__ = ["Field", "FunctionField", "ParameterField", "SpeedField", "as_field", "HopfPoint",
           "first_lyapunov_coefficient", "hopf_cycle_guess", "hopf_point", "PeriodicOrbit", "periodic_orbit", "flow",
           "orbit_trajectory", "floquet", "guess_from_trajectory", "ORBIT_STATUS", "ORBIT_CONVERGED",
           "ORBIT_NOT_CONVERGED", "ORBIT_NONFINITE", "ORBIT_TRIVIAL"]

from jaxrail.stability.nonlinear.arclength import (BRANCH_COMPLETE, BRANCH_MONITOR_LIMIT, BRANCH_NONFINITE,
                                                   BRANCH_PARAMETER_LIMIT, BRANCH_START_FAILED, BRANCH_STATUS,
                                                   BRANCH_STEP_COLLAPSE, pseudo_arclength)
from jaxrail.stability.nonlinear.continuation import (EVENT_AMPLITUDE_LIMIT, EVENT_FOLD, EVENT_HOPF,
                                                      EVENT_PERIOD_DOUBLING, EVENT_TORUS, EVENTS, Branch,
                                                      cycle_branch, equilibrium_branch, orbit_branch)

__all__ += ["BRANCH_STATUS", "BRANCH_COMPLETE", "BRANCH_PARAMETER_LIMIT", "BRANCH_MONITOR_LIMIT",
            "BRANCH_STEP_COLLAPSE", "BRANCH_NONFINITE", "BRANCH_START_FAILED", "pseudo_arclength", "Branch",
            "cycle_branch", "orbit_branch", "equilibrium_branch", "EVENTS", "EVENT_FOLD", "EVENT_PERIOD_DOUBLING", "EVENT_TORUS",
            "EVENT_AMPLITUDE_LIMIT", "EVENT_HOPF"]

from jaxrail.stability.nonlinear.critical import (FOLD_BRANCH_FAILED, FOLD_FOUND, FOLD_NOT_FOUND, FOLD_STATUS,
                                                  NCS_BRANCH_FAILED, NCS_FOLD, NCS_HOPF, NCS_NO_FOLD, NCS_NO_HOPF,
                                                  NCS_STATUS, CycleFold, NonlinearCriticalSpeed, cycle_fold,
                                                  nonlinear_critical_speed)

__all__ += ["NonlinearCriticalSpeed", "nonlinear_critical_speed", "NCS_STATUS", "NCS_FOLD", "NCS_HOPF",
            "NCS_NO_HOPF", "NCS_BRANCH_FAILED", "NCS_NO_FOLD", "CycleFold", "cycle_fold", "FOLD_STATUS",
            "FOLD_FOUND", "FOLD_NOT_FOUND", "FOLD_BRANCH_FAILED"]

from jaxrail.stability.nonlinear.diagram import BifurcationDiagram, bifurcation_diagram

__all__ += ["BifurcationDiagram", "bifurcation_diagram"]
