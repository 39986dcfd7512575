"""jaxrail.design.nsga2 against pymoo's NSGA-II (test extra) at equal budget: the hypervolume
of the final first front on ZDT1 (d = 30) and DTLZ2 (M = 3, d = 7), three runs each."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrail.design import hypervolume, nsga2

pytest.importorskip("pymoo")
from pymoo.algorithms.moo.nsga2 import NSGA2  # noqa: E402
from pymoo.optimize import minimize  # noqa: E402
from pymoo.problems import get_problem  # noqa: E402

POP, GEN, RUNS = 100, 100, 3


@jax.jit
def _zdt1(u):
    f1 = u[:, 0]
    g = 1.0 + 9.0 * jnp.mean(u[:, 1:], axis=1)
    return jnp.stack([f1, g * (1.0 - jnp.sqrt(f1 / g))], 1)


@jax.jit
def _dtlz2(u):
    g = jnp.sum((u[:, 2:] - 0.5) ** 2, axis=1)
    t = u[:, :2] * jnp.pi / 2
    return (1 + g)[:, None] * jnp.stack([jnp.cos(t[:, 0]) * jnp.cos(t[:, 1]), jnp.cos(t[:, 0]) * jnp.sin(t[:, 1]),
                                         jnp.sin(t[:, 0])], 1)


@pytest.mark.slow
@pytest.mark.parametrize("name, fn, d, best", [("zdt1", _zdt1, 30, 1.21 - 1.0 / 3.0),
                                               ("dtlz2", _dtlz2, 7, 1.331 - np.pi / 6.0)])
def test_hypervolume_at_equal_budget_matches_pymoo(name, fn, d, best):
    """Both start from a random population of 100 and run 100 offspring generations (pymoo:
    ``n_gen = 101`` counts the initial one); reference point 1.1 in every objective, exact front
    hypervolume ``best``.  Measured (2 cores): ZDT1 0.839 against pymoo's 0.848, DTLZ2 0.703
    against 0.700 (means of three runs; the exact fronts 0.877 and 0.807)."""
    M = 2 if name == "zdt1" else 3
    ref = np.full(M, 1.1)
    ours = [hypervolume(nsga2(fn, d, key=jax.random.key(k), population=POP, generations=GEN).pareto_objectives, ref)
            for k in range(RUNS)]
    problem = get_problem(name, n_var=d) if M == 2 else get_problem(name, n_var=d, n_obj=M)
    theirs = [hypervolume(minimize(problem, NSGA2(pop_size=POP), ("n_gen", GEN + 1), seed=k).F, ref)
              for k in range(RUNS)]
    assert np.mean(ours) >= 0.97 * np.mean(theirs), (ours, theirs)
    assert 0.85 * best < np.mean(ours) <= best and np.mean(theirs) <= best     # 100 points: 96 % (ZDT1), 87 %
