"""Linear stability: equilibria, exact linearisation, modes, root loci, critical speed.

    import jaxrail as jr
    m = jr.stability.modes(model, speed=300 / 3.6)        # eigenvalues, ζ, f, shapes, kind
    rl = jr.stability.root_locus(model, speeds)           # tracked loci
    vc = jr.stability.critical_speed(model, bracket=(20, 150))   # differentiable
    vb = jr.stability.critical_speed_batch(model, where=..., values=...)   # sharded population

Nonlinear stability (limit cycles, continuation, folds, nonlinear critical speeds) is in
`jaxrail.stability.nonlinear` (docs/nonlinear.md).

Sign convention: damping ratio ζ = −Re λ/|λ| (positive = damped).
"""

from jaxrail.stability.critical_speed import (CS_FALLBACK, CS_INVALID_INPUT, CS_NEWTON, CS_NO_CROSSING, CS_NONFINITE,
                                              CS_NOT_CONVERGED, CS_UNSTABLE_AT_LOWER, LINEARIZATIONS, MIXED_SWEEP_RECHECK,
                                              STATUS,
                                              CriticalSpeed, SpeedExpansion, critical_speed, hopf_margin,
                                              speed_expansion)
from jaxrail.stability.critical_speed_batch import critical_speed_batch
from jaxrail.stability.critical_speed_gradient import critical_speed_gradient
from jaxrail.stability.sparsity import Sparsity, column_colouring, jacobian_sparsity
from jaxrail.stability.equilibrium import Equilibrium, equilibrium
from jaxrail.stability.linearize import LATERAL_DOFS, equivalent_clearance_stiffness, lateral_indices, linearize
from jaxrail.stability.modes import (HUNTING_KINDS, KINDS, Modes, classify, damping_ratio, eig, frequency,
                                     kind_codes, min_damping_ratio, modes)
from jaxrail.stability.root_locus import (RootLocus, root_locus, thmm, track_modes, velocity_jump,
                                          with_conicity)
from jaxrail.stability import nonlinear  # noqa: E402  (periodic orbits, continuation, nonlinear critical speed)

__all__ = ["equilibrium", "Equilibrium", "linearize", "lateral_indices", "equivalent_clearance_stiffness",
           "LATERAL_DOFS", "modes", "Modes", "eig", "classify", "damping_ratio", "frequency", "kind_codes",
           "min_damping_ratio", "KINDS", "HUNTING_KINDS", "root_locus", "RootLocus", "track_modes", "thmm",
           "velocity_jump", "with_conicity", "critical_speed", "critical_speed_batch", "critical_speed_gradient", "CriticalSpeed", "hopf_margin", "STATUS",
           "CS_NEWTON", "CS_FALLBACK", "CS_NO_CROSSING", "CS_UNSTABLE_AT_LOWER", "CS_NOT_CONVERGED",
           "CS_NONFINITE", "CS_INVALID_INPUT", "speed_expansion", "SpeedExpansion", "LINEARIZATIONS", "MIXED_SWEEP_RECHECK",
           "Sparsity", "jacobian_sparsity", "column_colouring"]
