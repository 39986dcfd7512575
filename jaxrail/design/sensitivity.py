"""Sensitivity of study outputs to design parameters: global (sample-based Pearson
correlation; variance-based indices by the multiplicative dimensional reduction method,
M-DRM, as in seed 003) and local (exact, normalised gradients).

    u = space.sample(key, 512)                       # Latin hypercube on the unit cube
    y = jax.vmap(lambda ui: study(space.apply(model, ui)))(u)
    r = pearson(space.values(u), y)                  # (d, M) correlation coefficients

    e = elasticities(study, model, space)            # θᵢ/y ∂y/∂θᵢ at the base design

Pearson's r measures the *linear* association over the sampled space (|r| → 1: the output
follows the parameter linearly; r² is the share of output variance a linear fit in that
parameter alone explains when the inputs are independent).  The elasticity
εᵢ = (θᵢ / y) ∂y/∂θᵢ is the local relative sensitivity (percent output change per percent
parameter change) at one design, from one forward-mode derivative — instead of 2d finite
differences.
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from jaxrail.design.space import DesignSpace

__all__ = ["pearson", "correlation_ratio", "elasticities", "mdrm", "MDRMResult"]


def pearson(x: Float[Array, "n d"], y: Float[Array, "n ..."], *, valid: Bool[Array, " n"] | None = None
            ) -> Float[Array, "d ..."]:
    """Pearson correlation coefficient of every input column with every output.

    Args:
        x: inputs, one row per sample (n, d).
        y: outputs (n,) or (n, M).
        valid: samples to use (default: rows of y that are all finite) — failed members of
            a population are left out instead of turning every coefficient into NaN.

    Returns:
        r with shape (d,) for a vector y, else (d, M); NaN where a column is constant over
        the valid samples (or fewer than two are valid).
    """
    x = jnp.asarray(x)
    y = jnp.asarray(y)
    if x.ndim != 2:
        raise ValueError(f"pearson: x must be (n, d), got shape {x.shape}")
    vec = y.ndim == 1
    y2 = y[:, None] if vec else y.reshape(y.shape[0], -1)
    if y2.shape[0] != x.shape[0]:
        raise ValueError(f"pearson: x and y need the same number of samples, got {x.shape[0]} and {y.shape[0]}")
    if valid is None:
        valid = jnp.all(jnp.isfinite(y2), axis=1) & jnp.all(jnp.isfinite(x), axis=1)
    w = jnp.asarray(valid, x.dtype)
    n = jnp.sum(w)
    xs, ys = jnp.where(w[:, None] > 0, x, 0.0), jnp.where(w[:, None] > 0, y2, 0.0)
    xc = (xs - jnp.sum(w[:, None] * xs, 0) / n) * w[:, None]
    yc = (ys - jnp.sum(w[:, None] * ys, 0) / n) * w[:, None]
    cov = xc.T @ yc
    sx, sy = jnp.sqrt(jnp.sum(xc * xc, 0)), jnp.sqrt(jnp.sum(yc * yc, 0))
    den = sx[:, None] * sy[None, :]
    r = jnp.where((den > 0) & (n >= 2), cov / jnp.where(den > 0, den, 1.0), jnp.nan)
    return r[:, 0] if vec else r.reshape((x.shape[1],) + y.shape[1:])


def correlation_ratio(x: Float[Array, "n d"], y: Float[Array, " n"], *, bins: int = 20) -> Float[Array, " d"]:
    """Pearson's correlation ratio η²ᵢ = Var(E[y | xᵢ]) / Var(y), estimated from a sample by
    splitting each input into ``bins`` equal-count bins: a model-free estimate of the
    first-order (Sobol) index of independent inputs (bias ≈ (bins − 1)/n).  Samples with a
    non-finite y are left out.  Returns NaN where y is constant."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if x.ndim != 2 or y.ndim != 1 or x.shape[0] != y.shape[0]:
        raise ValueError(f"correlation_ratio: x must be (n, d) and y (n,), got {x.shape} and {y.shape}")
    if not 2 <= int(bins) <= x.shape[0] // 2:
        raise ValueError(f"correlation_ratio: bins must be in [2, n/2], got {bins} for n = {x.shape[0]}")
    ok = np.isfinite(y) & np.all(np.isfinite(x), axis=1)
    x, y = x[ok], y[ok]
    var = np.var(y)
    out = np.full(x.shape[1], np.nan)
    if not var > 0:
        return out
    for i in range(x.shape[1]):
        groups = np.array_split(y[np.argsort(x[:, i], kind="stable")], int(bins))
        means = np.array([g.mean() for g in groups])
        sizes = np.array([g.size for g in groups])
        out[i] = np.sum(sizes * (means - y.mean()) ** 2) / y.size / var
    return out


def elasticities(study: Callable, model, space: DesignSpace, u: Float[Array, " d"] | None = None
                 ) -> Float[Array, "d ..."]:
    """Normalised local sensitivities εᵢ = (θᵢ / y) ∂y/∂θᵢ of ``study(model)`` at the design
    u (default: the base model's own values of the parameters), by forward-mode autodiff.

    ``study`` maps a model to a scalar or an array of outputs; the result has the
    parameter axis first.  A parameter addressing a leaf of several entries (e.g. every
    primary spring) is differentiated as one scalar that fills the leaf."""
    if u is None:
        theta = jnp.stack([jnp.mean(jnp.asarray(p.where(model), jnp.result_type(float))) for p in space.parameters])
    else:
        theta = space.values(u)

    def f(th):
        y = jnp.asarray(study(space.apply_values(model, th)))
        return y, y

    J, y = jax.jacfwd(f, has_aux=True)(theta)      # J (..., d); y from the same primal pass
    J = jnp.moveaxis(J, -1, 0)                     # (d, ...)
    return J * theta.reshape((-1,) + (1,) * y.ndim) / y


class MDRMResult(eqx.Module):
    """Variance-based sensitivity indices from `mdrm` (NumPy arrays; the parameter axis
    first, then the output axes).

    Attributes:
        first_order: S_i, the share of the output variance explained by x_i alone.
        total: S_i^T, the share involving x_i (alone or with others); S_i ≤ S_i^T.
        mean, variance: of the output under the M-DRM approximation.
        cut_value: the output at the cut centre.
        evaluations: function evaluations used (d·N + 1).
        nodes, weights: the quadrature rule in the unit-cube coordinate (N,).
    """

    first_order: np.ndarray
    total: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    cut_value: np.ndarray
    evaluations: int
    nodes: np.ndarray
    weights: np.ndarray


def _quadrature(distribution, n, sigma):
    if distribution == "uniform":                      # u ~ U(0, 1): Gauss–Legendre
        x, w = np.polynomial.legendre.leggauss(n)
        return 0.5 * (x + 1.0), 0.5 * w
    if distribution == "normal":                       # u ~ N(1/2, σ²): Gauss–Hermite (probabilists')
        x, w = np.polynomial.hermite_e.hermegauss(n)
        return 0.5 + sigma * x, w / np.sqrt(2.0 * np.pi)
    raise ValueError(f"mdrm: distribution must be 'uniform' or 'normal', got {distribution!r}")


def mdrm(fn: Callable[[Array], Array], space: DesignSpace, *, n_points: int = 9, cut=None,
         distribution: str = "uniform", sigma: float = 1.0 / 6.0) -> MDRMResult:
    """Global sensitivity indices by the multiplicative dimensional reduction method
    (Zhang & Pandey 2014, Struct. Safety 51; seed 003 eqs. 22–26).

    The output is approximated as f(x) ≈ f(c)^(1−d) Πᵢ f(xᵢ, c₋ᵢ) (one-dimensional cuts through
    the cut centre c), which gives the variance-based indices in closed form from the mean
    αᵢ and mean square βᵢ of each cut function, integrated by an ``n_points`` Gauss rule:

        Sᵢ = (βᵢ/αᵢ² − 1) / (Πₖ βₖ/αₖ² − 1),    Sᵢᵀ = (1 − αᵢ²/βᵢ) / (1 − Πₖ αₖ²/βₖ).

    Exact for a product of one-dimensional factors (within the quadrature); d·N + 1
    evaluations instead of the thousands of a Monte Carlo (Sobol/Saltelli) estimate.

    Args:
        fn: u (n, d) → outputs (n,) or (n, M), on the host (jitted/vmapped/sharded); the
            output must not vanish on the cuts (the product form; a shift by a constant
            changes the indices, so use a quantity that keeps its sign, e.g. a margin
            or an index, not a signed difference around zero).
        space: the `DesignSpace` (the inputs are independent, distributed in the unit-cube
            coordinate: for a ``log=True`` parameter, log-uniform / log-normal in θ).
        n_points: N, the Gauss points per dimension (seed 003: 9–12).
        cut: the cut centre c in the unit cube (default: the distribution's mean, 1/2).
        distribution: ``"uniform"`` (u ~ U(0, 1), Gauss–Legendre) or ``"normal"``
            (u ~ N(1/2, ``sigma``²), Gauss–Hermite; seed 003 uses lognormal parameters, i.e.
            ``log=True`` and ``"normal"``).  Normal nodes may leave [0, 1]: `DesignSpace.values`
            extrapolates the linear or log map.

    Returns:
        `MDRMResult`; indices are NaN where a cut mean αᵢ is zero or the approximated
        variance vanishes (a constant output), and for outputs with non-finite values.
    """
    d = space.dimension
    n = int(n_points)
    if n < 2:
        raise ValueError(f"mdrm: n_points must be >= 2, got {n_points}")
    if not sigma > 0:
        raise ValueError(f"mdrm: sigma must be > 0, got {sigma}")
    nodes, weights = _quadrature(distribution, n, float(sigma))
    c = np.full(d, 0.5) if cut is None else np.asarray(cut, float)
    if c.shape != (d,):
        raise ValueError(f"mdrm: cut must have shape ({d},), got {c.shape}")
    U = np.repeat(c[None, :], d * n + 1, axis=0)
    for k in range(d):
        U[1 + k * n:1 + (k + 1) * n, k] = nodes
    Y = np.asarray(fn(jnp.asarray(U)), dtype=float)
    if Y.shape[0] != U.shape[0]:
        raise ValueError(f"mdrm: fn must return one row per design ({U.shape[0]}), got shape {Y.shape}")
    f0, cuts = Y[0], Y[1:].reshape((d, n) + Y.shape[1:])
    w = weights.reshape((1, n) + (1,) * (Y.ndim - 1))
    alpha = np.sum(w * cuts, axis=1)
    beta = np.sum(w * cuts ** 2, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(alpha != 0, beta / alpha ** 2, np.nan)               # βᵢ/αᵢ² ≥ 1
        prod = np.prod(ratio, axis=0)
        first = (ratio - 1.0) / (prod - 1.0)
        total = (1.0 - 1.0 / ratio) / (1.0 - 1.0 / prod)
        mean = f0 ** (1 - d) * np.prod(alpha, axis=0)
        second = f0 ** (2 * (1 - d)) * np.prod(beta, axis=0)
    ok = np.isfinite(first) & np.isfinite(total) & (prod - 1.0 > 1e-14)
    return MDRMResult(first_order=np.where(ok, first, np.nan), total=np.where(ok, total, np.nan), mean=mean,
                      variance=second - mean ** 2, cut_value=f0, evaluations=int(U.shape[0]), nodes=nodes,
                      weights=weights)
