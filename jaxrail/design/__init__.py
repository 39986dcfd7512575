"""Design studies on populations of models: design spaces and sampling, multi-objective
optimisation (NSGA-II, MOPSO, gradient/optax), front indicators and sensitivity analysis (Pearson, M-DRM, RBF-HDMR,
Sobol' indices, DGSM, elasticities).

See docs/design.md and notebooks/07_design_studies.ipynb.
"""

from jaxrail.design.gradient import (OPT_CONVERGED, OPT_MAX_STEPS, OPT_NONFINITE, OPT_STALLED, STATUS_OPT,
                                     OptimizeResult, ParetoFront, minimize, pareto_front, simplex_weights)
from jaxrail.design.hdmr import HDMRResult, HDMRSurrogate, rbf_hdmr
from jaxrail.design.indicators import generational_distance, hypervolume
from jaxrail.design.mopso import grid_cells, mopso
from jaxrail.design.nsga2 import (ParetoResult, crowding_distance, dominates, nondominated_rank, nsga2,
                                  polynomial_mutation, sbx_crossover)
from jaxrail.design.sensitivity import (DGSMResult, MDRMResult, SobolResult, correlation_ratio, dgsm, elasticities, mdrm,
                                       pearson, saltelli_design, sobol_indices)
from jaxrail.design.space import DesignSpace, Parameter, latin_hypercube

__all__ = ["DesignSpace", "Parameter", "latin_hypercube", "nsga2", "ParetoResult", "nondominated_rank", "crowding_distance",
           "dominates", "sbx_crossover", "polynomial_mutation", "pearson", "correlation_ratio", "elasticities", "mdrm",
           "MDRMResult", "sobol_indices", "SobolResult", "saltelli_design", "dgsm", "DGSMResult", "mopso", "grid_cells", "hypervolume", "generational_distance",
           "rbf_hdmr", "HDMRResult", "HDMRSurrogate", "minimize", "OptimizeResult", "pareto_front", "ParetoFront",
           "simplex_weights", "STATUS_OPT", "OPT_CONVERGED", "OPT_STALLED", "OPT_MAX_STEPS", "OPT_NONFINITE"]
