"""jaxrail.stability on the real high-speed car: ``VehicleModel(high_speed_car(),
ContactTable.from_conicity(λ), config="lateral")`` (40 states, every one lateral).

References: exact Jacobians (`linearize`) at other speeds, a fine bisection on the
eigenvalue margin of the exact Jacobian (NumPy eigenvalues), central finite differences
of the critical speed itself.  Each function is compiled once (the model is an argument),
so the module's cost is compilation.

The critical speed and its gradient are the library's own programs (`critical_speed`,
`critical_speed_gradient`) with the options of the README's `critical-speed --grad`
command, so the gradient compiled by tests/test_readme.py is read from the session's
persistent cache here.  Measured on the 2-core machine: the gradient test 386 s at load
6.5 when it compiled its own `jax.grad` lambda; 94 s with the cached program at load ~2
(110 s with the fresh-clone CI's cache, the central differences' jitted critical speed
included).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail as jr
from jaxrail import stability as st
from jaxrail.contact import ContactTable

PARAMS = jr.vehicles.high_speed_car()
R0 = float(PARAMS.wheelset.radius)
BRACKET = (20.0, 400.0)


def car(lam):
    return jr.VehicleModel(PARAMS, ContactTable.from_conicity(lam, r0=R0, name="linear conicity"), config="lateral")


# The library's own programs, with the options the README's `critical-speed --grad` command
# uses: the CLI test, notebook 05 and this module then share their compiles through the
# persistent cache (tests/conftest.py) instead of compiling three different lambdas.
def CS(m):
    return st.critical_speed(m, bracket=BRACKET)


# Central differences step zero-valued leaves to negative values (e.g. a zero damping), which
# the concrete-input checks of `critical_speed` refuse; under jit they are traced, not checked.
CS_FD = eqx.filter_jit(CS)
LIN = eqx.filter_jit(lambda m, v: st.linearize(m, v))


def _margin(model, v, threshold=0.0):
    lam = np.linalg.eigvals(np.asarray(LIN(model, jnp.asarray(v, jnp.result_type(float)))))
    return float(st.hopf_margin(jnp.asarray(lam), threshold=threshold)[0])


def _bisect(model, lo, hi, threshold=0.0, iters=60):
    """Reference: bisection on min over oscillatory modes of (ζ − threshold), exact A, NumPy eigvals."""
    a, b = lo, hi
    assert _margin(model, a, threshold) >= 0 > _margin(model, b, threshold)
    for _ in range(iters):
        m = 0.5 * (a + b)
        a, b = (m, b) if _margin(model, m, threshold) >= 0 else (a, m)
    return 0.5 * (a + b)


def test_state_matrix_is_rational_in_speed():
    """A(v) = C₀ + C₁/v + C₂ v, speed only in the velocity columns (what `critical_speed`'s
    default ``linearization="fit-velocity"`` assumes): fit at 3 speeds, check at 2 others."""
    m = car(0.18)
    vf = np.array([20.0, 89.4, 400.0])
    A = np.stack([np.asarray(LIN(m, jnp.asarray(v))) for v in vf])
    B = np.stack([np.ones(3), 1 / vf, vf], 1)
    C = np.linalg.solve(B, A.reshape(3, -1)).reshape(3, 40, 40)
    for v in (33.3, 171.0):
        ref = np.asarray(LIN(m, jnp.asarray(v)))
        np.testing.assert_allclose(C[0] + C[1] / v + C[2] * v, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    vel = np.asarray([k == "velocity" for k in m.layout.kinds])
    assert np.all(np.abs(C[1:, :, ~vel]) <= 1e-12 * np.abs(A).max())
    assert np.abs(C[1][:, vel]).max() > 0 and np.abs(C[2][:, vel]).max() > 0   # creep 1/V, gyroscopic V
    # the compressed (coloured) fit equals the fit of exact Jacobians; 221 non-zeros, 30 tangents, 74 columns
    sp = st.jacobian_sparsity(m)
    assert np.all(sp.pattern >= (np.abs(A).max(0) > 0))
    assert sp.n_colours < 20
    Cs = eqx.filter_jit(lambda q: st.speed_expansion(q, BRACKET, sparsity=sp).coefficients)(m)
    np.testing.assert_allclose(np.asarray(Cs), C, rtol=0, atol=1e-12 * np.abs(A).max())


@pytest.mark.parametrize("lam", [0.18, 0.3, 0.41])
def test_critical_speed_equals_fine_bisection(lam):
    m = car(lam)
    r = CS(m)
    assert int(r.status) == st.CS_NEWTON, r.message
    assert float(r.residual) < 1e-9
    ref = _bisect(m, float(r.bracket[0]), float(r.bracket[1]))
    assert abs(float(r.speed) - ref) / ref < 1e-6, (float(r.speed), ref)
    np.testing.assert_allclose(st.damping_ratio(r.eigenvalue), 0.0, atol=1e-9)
    assert r.kind in st.HUNTING_KINDS


def _fd_step(path: str, x: float) -> float:
    """Central-difference step: 1e-5 relative; absolute for leaves that are zero."""
    if x != 0.0:
        return 1e-5 * abs(x)
    if "damping" in path or path.endswith(".cx") or path.endswith(".cy"):
        return 10.0              # N s/m
    if "stiffness" in path:
        return 1e3               # N/m (or N m/rad)
    return 1e-6                  # m, rad


def test_gradient_every_parameter_leaf_vs_central_fd():
    """jax.grad of the critical speed vs central differences for every scalar of every
    array leaf of the vehicle parameters (93), the creep law (5) and the model (1), and
    along d(table)/dλ for the contact table (its grid arrays enter only through that
    direction in a linear-conicity study).

    Criterion per scalar: |g − fd| ≤ 1e-4 |fd| + atol, atol = 1e-9 v/h (the FD rounding
    noise of a critical speed converged to ~1e-11 relative: zero-derivative leaves are
    checked against it absolutely)."""
    m = car(0.18)
    r0, g = st.critical_speed_gradient(m, bracket=BRACKET)
    v0 = float(r0.speed)
    assert bool(r0.converged) and abs(v0 - float(CS(m).speed)) <= 1e-10 * v0
    none_leaf = lambda x: x is None  # noqa: E731  (None fields, e.g. a table without a patch, align with g's Nones)
    flat, treedef = jax.tree_util.tree_flatten_with_path(m, is_leaf=none_leaf)
    gflat = jax.tree_util.tree_leaves(g, is_leaf=none_leaf)
    assert len(gflat) == len(flat)
    leaves = [x for _, x in flat]
    worst, n_checked, n_zero = 0.0, 0, 0
    for i, ((path, x), gi) in enumerate(zip(flat, gflat)):
        name = jax.tree_util.keystr(path)
        if name.startswith(".contact") or not eqx.is_inexact_array(x):
            continue
        xa, ga = np.asarray(x), np.asarray(gi)
        for k in range(xa.size):
            h = _fd_step(name, float(xa.flat[k]))

            def bump(d):
                e = np.zeros(xa.shape)
                e.flat[k] = d
                new = [jnp.asarray(xa + e, x.dtype) if j == i else l for j, l in enumerate(leaves)]
                return jax.tree_util.tree_unflatten(treedef, new)

            fd = (float(CS_FD(bump(h)).speed) - float(CS_FD(bump(-h)).speed)) / (2 * h)
            gk = float(ga.flat[k])
            atol = 1e-9 * v0 / h
            err = abs(gk - fd)
            assert err <= 1e-4 * abs(fd) + atol, (name, k, gk, fd)
            worst = max(worst, err / max(abs(fd), atol))
            n_checked += 1
            n_zero += int(abs(fd) <= atol)
    assert n_checked >= 90, n_checked
    # contact table: the directional derivative along d(table)/dλ equals d v/dλ by FD
    _, dtab = jax.jvp(lambda l: ContactTable.from_conicity(l, r0=R0, name="linear conicity"),
                      (jnp.asarray(0.18),), (jnp.asarray(1.0),))
    dv_dlam = sum(float(jnp.vdot(a, b)) for a, b in zip(
        jax.tree_util.tree_leaves(g.contact, is_leaf=none_leaf), jax.tree_util.tree_leaves(dtab, is_leaf=none_leaf))
        if a is not None and eqx.is_inexact_array(b))
    h = 1e-5 * 0.18
    fd = (float(CS_FD(car(0.18 + h)).speed) - float(CS_FD(car(0.18 - h)).speed)) / (2 * h)
    assert abs(dv_dlam - fd) <= 1e-4 * abs(fd), (dv_dlam, fd)
    assert dv_dlam < 0                       # higher conicity, lower critical speed
