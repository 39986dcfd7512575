"""jaxrail.design MOPSO and front indicators against references: the analytic ZDT1 front,
brute-force hypercube occupancy, hand-computed and Monte Carlo hypervolumes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrail.design import generational_distance, grid_cells, hypervolume, mopso


def _zdt1(u):
    f1 = u[:, 0]
    g = 1.0 + 9.0 * jnp.mean(u[:, 1:], axis=1)
    return jnp.stack([f1, g * (1.0 - jnp.sqrt(f1 / g))], 1)


_FRONT = np.stack([np.linspace(0, 1, 4001), 1 - np.sqrt(np.linspace(0, 1, 4001))], 1)


def test_hypervolume_equals_hand_computation_and_monte_carlo():
    # 2-D staircase (1, 3) (2, 2) (3, 1) under (4, 4): 3·1 + 2·1 + 1·1 = 6; a dominated point,
    # a point outside the reference and a NaN row change nothing
    F = np.array([[1, 3], [2, 2], [3, 1], [2.5, 2.5], [5, 0], [np.nan, 0]], float)
    assert hypervolume(F, [4, 4]) == pytest.approx(6.0, abs=1e-12)
    assert hypervolume(np.zeros((0, 2)), [1, 1]) == 0.0
    # 3-D: two boxes [0,2]x[0,1]x[0,1] ∪ [0,1]x[0,2]x[0,2] - overlap [0,1]^3 = 2 + 4 - 1 = 5 (ref 0)
    G = np.array([[-2, -1, -1], [-1, -2, -2]], float)
    assert hypervolume(G, [0, 0, 0]) == pytest.approx(5.0, abs=1e-12)
    rng = np.random.default_rng(0)
    P = rng.uniform(size=(25, 3))
    P = P / np.linalg.norm(P, axis=1, keepdims=True)            # points on a sphere octant
    z = rng.uniform(size=(400_000, 3)) * 1.2
    dominated = np.zeros(len(z), bool)
    for p in P:
        dominated |= np.all(z >= p, axis=1)
    mc = dominated.mean() * 1.2 ** 3
    assert hypervolume(P, [1.2, 1.2, 1.2]) == pytest.approx(mc, rel=5e-3)
    with pytest.raises(ValueError, match="reference"):
        hypervolume(F, [1, 2, 3])


def test_grid_cells_equal_brute_force_occupancy():
    rng = np.random.default_rng(2)
    F = rng.uniform(size=(60, 2)) * [3.0, 1.0] + [1.0, -2.0]
    valid = rng.uniform(size=60) > 0.2
    cube, count = map(np.asarray, grid_cells(jnp.asarray(F), jnp.asarray(valid), 4))
    lo, hi = F[valid].min(0), F[valid].max(0)
    cell = np.clip(np.floor(4 * (F - lo) / (hi - lo)), 0, 3).astype(int)
    ref = cell[:, 0] + 4 * cell[:, 1]
    np.testing.assert_array_equal(cube[valid], ref[valid])
    brute = np.array([np.sum(valid & (ref == ref[i])) if valid[i] else 0 for i in range(60)])
    np.testing.assert_array_equal(count, brute)
    assert np.all(cube[~valid] == -1)


def test_mopso_finds_the_analytic_zdt1_front():
    """ZDT1 (Zitzler, Deb & Thiele 2000): front f2 = 1 − √f1, f1 ∈ [0, 1]; its hypervolume
    with reference (1.1, 1.1) is ∫₀¹ (0.1 + √f1) df1 + 0.1·1.1 = 0.1 + 2/3 + 0.11."""
    res = mopso(_zdt1, 6, key=jax.random.key(0), population=100, iterations=100)
    F = res.pareto_objectives
    assert 60 <= len(F) <= 100 and res.evaluations == 100 * 101
    assert np.all(res.feasible) and np.all(res.rank == 0)
    assert generational_distance(F, _FRONT) < 0.02
    assert F[:, 0].min() < 0.02 and F[:, 0].max() > 0.95
    assert np.max(np.diff(np.sort(F[:, 0]))) < 0.1
    hv_exact = 0.1 + 2.0 / 3.0 + 0.11
    assert hypervolume(_FRONT, [1.1, 1.1]) == pytest.approx(hv_exact, rel=5e-4)   # staircase of 4001 points
    assert hypervolume(F, [1.1, 1.1]) > 0.97 * hv_exact
    # the archive only improves: hypervolume of the history is non-decreasing
    hv = [hypervolume(h, [1.1, 1.1]) for h in res.history[::10]]
    assert all(b >= a - 1e-12 for a, b in zip(hv, hv[1:]))
    # archive members are mutually non-dominated and reproducible from the key
    dom = np.all(F[:, None] <= F[None], -1) & np.any(F[:, None] < F[None], -1)
    assert not dom.any()
    res2 = mopso(_zdt1, 6, key=jax.random.key(0), population=100, iterations=100)
    np.testing.assert_array_equal(res.x, res2.x)


def _dtlz2(u, M=3):
    g = jnp.sum((u[:, M - 1:] - 0.5) ** 2, axis=1)
    t = u[:, :M - 1] * jnp.pi / 2
    return (1 + g)[:, None] * jnp.stack([jnp.cos(t[:, 0]) * jnp.cos(t[:, 1]), jnp.cos(t[:, 0]) * jnp.sin(t[:, 1]),
                                         jnp.sin(t[:, 0])], 1)


def test_mopso_three_objectives_dtlz2_keeps_its_spread():
    """DTLZ2 (Deb, Thiele, Laumanns & Zitzler 2002), M = 3, d = 5: the front is the unit
    sphere's octant, hypervolume 1.1³ − π/6 = 0.807 for reference (1.1, 1.1, 1.1) (a finite
    set reaches less).  Regression: removing at random among one-member grid cubes let the
    archive contract to the octant's centre (hypervolume 0.19 after 100 iterations)."""
    res = mopso(_dtlz2, 5, key=jax.random.key(0), population=100, iterations=100)
    F = res.pareto_objectives
    assert len(F) == 100
    assert np.mean(np.abs(np.linalg.norm(F, axis=1) - 1.0)) < 0.01          # on the sphere
    assert np.all(F.max(axis=0) > 0.95)                                      # the three corners
    assert hypervolume(F, [1.1, 1.1, 1.1]) > 0.65                            # measured 0.707


def test_mopso_archive_capacity_and_failed_particles():
    """An overfull archive is cut to its capacity; particles failing (NaN) in a region of
    the space never enter it and the run finishes."""
    def obj(u):
        return jnp.where((u[:, :1] > 0.3) & (u[:, :1] < 0.5), jnp.nan, _zdt1(u))

    res = mopso(obj, 4, key=jax.random.key(1), population=60, iterations=40, archive=30)
    assert len(res.pareto_objectives) == 30
    assert np.all(np.isfinite(res.pareto_objectives))
    f1 = res.pareto_x[:, 0]
    assert not np.any((f1 > 0.3) & (f1 < 0.5)) and f1.min() < 0.05 and f1.max() > 0.9
    # nothing ever feasible: the final swarm comes back flagged
    res = mopso(lambda u: jnp.full((u.shape[0], 2), jnp.nan), 3, key=jax.random.key(0), population=8,
                iterations=2)
    assert not res.feasible.any() and res.x.shape == (8, 3)


def test_mopso_errors_name_the_argument():
    with pytest.raises(ValueError, match="population"):
        mopso(_zdt1, 3, key=jax.random.key(0), population=1)
    with pytest.raises(ValueError, match="mutation"):
        mopso(_zdt1, 3, key=jax.random.key(0), mutation=2.0)
    with pytest.raises(ValueError, match="mopso: objective must return"):
        mopso(lambda u: jnp.zeros((3, 2)), 3, key=jax.random.key(0), population=8, iterations=1)
    with pytest.raises(ValueError, match="grid"):
        mopso(lambda u: jnp.zeros((u.shape[0], 8)), 3, key=jax.random.key(0), population=8, iterations=1,
              grid=30)
