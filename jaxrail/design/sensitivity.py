"""Sensitivity of study outputs to design parameters: global (sample-based Pearson
correlation, as in seed 003's screening) and local (exact, normalised gradients).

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

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jaxrail.design.space import DesignSpace

__all__ = ["pearson", "elasticities"]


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
        return jnp.asarray(study(space.apply_values(model, th)))

    y = f(theta)
    J = jax.jacfwd(f)(theta)                       # (... , d)
    J = jnp.moveaxis(J, -1, 0)                     # (d, ...)
    return J * theta.reshape((-1,) + (1,) * y.ndim) / y
