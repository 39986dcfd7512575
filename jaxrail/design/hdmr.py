"""RBF-HDMR: a second-order high-dimensional model representation with Gaussian radial-basis
component functions, fitted to a sample, and the variance-based sensitivity indices of
that surrogate ([Li-yaw] §5.1, eqs. 8–13; Shan & Wang 2010, J. Mech. Des. 132(5)).

    u = space.sample(key, 400)                            # Latin hypercube, unit cube
    y = study(u)                                          # e.g. ride index per design
    res = rbf_hdmr(u, y)
    res.first_order, res.total, res.second_order, res.q2  # Sᵢ, TSᵢ, Sᵢⱼ, LOO R²
    res.surrogate(u_new)                                  # the fitted model, (d,) → ()

Model (unit-cube inputs u ∈ [0, 1]ᵈ, independent and uniform — for a ``log=True`` design
parameter that is log-uniform in θ)::

    f̂(u) = f₀ + Σᵢ Σₖ aᵢₖ φₖ(uᵢ) + Σ_{i<j} Σₖₗ bᵢⱼₖₗ ψₖ(uᵢ) ψₗ(uⱼ),
    φₖ(t) = exp(−(t − cₖ)² / (2σ²)),   cₖ = k/(K − 1),   σ = width/(K − 1)

(ψ the same on K₂ centres; ψₖ(uᵢ)ψₗ(uⱼ) is the Gaussian RBF of ‖(uᵢ, uⱼ) − (cₖ, cₗ)‖, [Li-yaw]
eq. 8 with the centres on a grid).  The weights are a ridge regression (the bias not
penalised; the ridge λ chosen by generalised cross-validation on a logarithmic grid), so
the fit is one SVD of the n × p design matrix; non-finite outputs (failed designs) get zero
weight.  The fit is judged by Q², the leave-one-out predictive R² (closed form for a linear
smoother: eᵢ/(1 − Hᵢᵢ)); trust the indices only when Q² is close to 1.

Indices: the ANOVA decomposition of f̂ under the uniform input measure, computed exactly
(Gauss–Legendre, 32 points per axis, exact to rounding for these Gaussians) — main effects
gᵢ(uᵢ) = E[f̂ | uᵢ] − E f̂ and pair effects gᵢⱼ = E[f̂ | uᵢ, uⱼ] − gᵢ − gⱼ − E f̂; a second-order
model has no higher terms, so D = Σ Dᵢ + Σ Dᵢⱼ and

    Sᵢ = Dᵢ / D,   Sᵢⱼ = Dᵢⱼ / D,   TSᵢ = Sᵢ + Σⱼ Sᵢⱼ        ([Li-yaw] eqs. 11–13).

Everything is JAX: `rbf_hdmr` jits, and vmaps over sample weights (bootstrap confidence
intervals in one call, see docs/design.md).
"""

from __future__ import annotations

import itertools
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxrail.design.sensitivity import _quadrature

__all__ = ["rbf_hdmr", "HDMRSurrogate", "HDMRResult"]

_N_QUAD = 32
_RIDGE_GRID = np.logspace(-12, 0, 49)            # λ / s_max² (GCV picks one)


def _gauss(t, centres, sigma):
    """Gaussian RBF values, t (...,) → (..., K)."""
    return jnp.exp(-0.5 * ((t[..., None] - centres) / sigma) ** 2)


class HDMRSurrogate(eqx.Module):
    """The fitted RBF-HDMR model f̂(u) (unit-cube inputs), a pytree: jit/vmap/grad-safe.

    Attributes:
        bias: f₀ (output units; the constant of the expansion, not the mean of f̂).
        first: aᵢₖ, (d, K).
        pair: bᵢⱼₖₗ, (P, K₂, K₂) for the P pairs in ``pairs``.
        pairs: the (i, j) pairs with a second-order component (static).
        centres, sigma: the first-order basis; pair_centres, pair_sigma: the pair basis.
    """

    bias: Float[Array, ""]
    first: Float[Array, "d K"]
    pair: Float[Array, "P K2 K2"]
    centres: Float[Array, " K"]
    sigma: float
    pair_centres: Float[Array, " K2"]
    pair_sigma: float
    pairs: tuple = eqx.field(static=True)

    def components(self, u: Float[Array, " d"]):
        """(first-order values (d,), pair values (P,)) at u (without f₀)."""
        f1 = jnp.sum(self.first * _gauss(u, self.centres, self.sigma), axis=-1)
        if not self.pairs:
            return f1, jnp.zeros((0,), u.dtype)
        ii, jj = (np.asarray(a) for a in zip(*self.pairs))
        pu = _gauss(u, self.pair_centres, self.pair_sigma)             # (d, K2)
        f2 = jnp.einsum("pk,pkl,pl->p", pu[ii], self.pair, pu[jj])
        return f1, f2

    def __call__(self, u: Float[Array, " d"]) -> Float[Array, ""]:
        f1, f2 = self.components(u)
        return self.bias + jnp.sum(f1) + jnp.sum(f2)


class HDMRResult(eqx.Module):
    """Result of `rbf_hdmr` (JAX arrays).

    Attributes:
        surrogate: the fitted `HDMRSurrogate`.
        first_order: Sᵢ (d,).
        second_order: Sᵢⱼ (d, d), symmetric, zero diagonal (and zero for pairs left out).
        total: TSᵢ = Sᵢ + Σⱼ Sᵢⱼ (d,).
        mean, variance: E f̂ and Var f̂ under uniform inputs (output units).
        q2: leave-one-out predictive R² of the fit (1 = perfect; ≤ 0 = no skill).
        r2: R² on the fitting sample.
        ridge: the λ/s_max² chosen by GCV.
        n_valid: samples used (finite outputs with non-zero weight).
    """

    surrogate: HDMRSurrogate
    first_order: Float[Array, " d"]
    second_order: Float[Array, "d d"]
    total: Float[Array, " d"]
    mean: Float[Array, ""]
    variance: Float[Array, ""]
    q2: Float[Array, ""]
    r2: Float[Array, ""]
    ridge: Float[Array, ""]
    n_valid: Float[Array, ""]


def _design_matrix(u, centres, sigma, pc, ps, pairs):
    B1 = _gauss(u, centres, sigma)                                     # (n, d, K)
    cols = [B1.reshape(u.shape[0], -1)]
    if pairs:
        ii, jj = (np.asarray(a) for a in zip(*pairs))
        B2 = _gauss(u, pc, ps)                                         # (n, d, K2)
        cols.append(jnp.einsum("npk,npl->npkl", B2[:, ii], B2[:, jj]).reshape(u.shape[0], -1))
    return jnp.concatenate(cols, axis=1)


@partial(jax.jit, static_argnames=("K", "K2", "width", "pairs"))
def _fit(u, y, weights, *, K, K2, width, pairs):
    n, d = u.shape
    dtype = u.dtype
    centres = jnp.linspace(0.0, 1.0, K, dtype=dtype)
    sigma = width / (K - 1)
    pc = jnp.linspace(0.0, 1.0, max(K2, 2), dtype=dtype)
    ps = width / (max(K2, 2) - 1)
    ok = jnp.isfinite(y) & jnp.all(jnp.isfinite(u), axis=1) & (weights > 0)
    w = jnp.where(ok, weights, 0.0)
    u = jnp.where(ok[:, None], u, 0.5)
    y = jnp.where(ok, y, 0.0)
    sw = jnp.sum(w)
    ymean = jnp.sum(w * y) / sw
    yscale = jnp.sqrt(jnp.sum(w * (y - ymean) ** 2) / sw)
    yscale = jnp.where(yscale > 0, yscale, 1.0)
    t = (y - ymean) / yscale
    Phi = _design_matrix(u, centres, sigma, pc, ps, pairs)
    pmean = jnp.sum(w[:, None] * Phi, axis=0) / sw
    sq = jnp.sqrt(w)
    A = (Phi - pmean) * sq[:, None]
    b = t * sq
    U, s, Vt = jnp.linalg.svd(A, full_matrices=False)
    Utb = U.T @ b
    lams = jnp.asarray(_RIDGE_GRID, dtype) * s[0] ** 2

    def gcv(lam):
        f = s ** 2 / (s ** 2 + lam)
        rss = jnp.sum(b ** 2) - jnp.sum((2.0 * f - f ** 2) * Utb ** 2)
        df = jnp.sum(f) + 1.0                                          # + the bias
        return sw * rss / jnp.maximum(sw - df, 1e-12) ** 2

    lam = lams[jnp.argmin(jax.vmap(gcv)(lams))]
    f = s ** 2 / (s ** 2 + lam)
    coef = Vt.T @ (s / (s ** 2 + lam) * Utb)
    fit = A @ coef                                                     # weighted, centred
    resid = b - fit
    lev = jnp.sum(U ** 2 * f, axis=1) + w / sw                         # Hᵢᵢ (with the bias)
    loo = jnp.where(w > 0, resid / jnp.maximum(1.0 - lev, 1e-12), 0.0)
    tss = jnp.sum(b ** 2)
    q2 = 1.0 - jnp.sum(loo ** 2) / tss
    r2 = 1.0 - jnp.sum(resid ** 2) / tss
    coef = coef * yscale
    first = coef[:d * K].reshape(d, K)
    pair = coef[d * K:].reshape(len(pairs), max(K2, 2), max(K2, 2)) if pairs else jnp.zeros((0, 2, 2), dtype)
    bias = ymean - pmean @ coef
    sur = HDMRSurrogate(bias=bias, first=first, pair=pair, centres=centres, sigma=float(sigma), pair_centres=pc,
                        pair_sigma=float(ps), pairs=pairs)
    return sur, q2, r2, lam / s[0] ** 2, jnp.sum(ok & (w > 0)).astype(dtype)


def _anova(sur: HDMRSurrogate, d: int):
    """Exact ANOVA variances of f̂ under u ~ U(0, 1)ᵈ: (mean, D_i (d,), D_ij (d, d))."""
    x, wq = _quadrature("uniform", _N_QUAD, None)
    x = jnp.asarray(x, sur.first.dtype)
    wq = jnp.asarray(wq, sur.first.dtype)
    G1 = _gauss(x, sur.centres, sur.sigma)                             # (Q, K)
    f1 = G1 @ sur.first.T                                              # (Q, d): fᵢ at the nodes
    m1 = wq @ f1                                                       # (d,)
    main = f1 - m1                                                     # (Q, d) centred fᵢ
    Dij = jnp.zeros((d, d), f1.dtype)
    mean = sur.bias + jnp.sum(m1)
    if sur.pairs:
        G2 = _gauss(x, sur.pair_centres, sur.pair_sigma)               # (Q, K2)
        ii, jj = (np.asarray(a) for a in zip(*sur.pairs))
        F = jnp.einsum("qk,pkl,rl->pqr", G2, sur.pair, G2)             # (P, Q, Q) f_ij(x_q, x_r)
        mu = jnp.einsum("pqr,q,r->p", F, wq, wq)
        ei = jnp.einsum("pqr,r->pq", F, wq) - mu[:, None]              # E_j f_ij − μ, function of u_i
        ej = jnp.einsum("pqr,q->pr", F, wq) - mu[:, None]              # E_i f_ij − μ, function of u_j
        main = main.at[:, ii].add(ei.T).at[:, jj].add(ej.T)
        g = F - mu[:, None, None] - ei[:, :, None] - ej[:, None, :]
        dij = jnp.einsum("pqr,q,r->p", g ** 2, wq, wq)
        Dij = Dij.at[ii, jj].set(dij).at[jj, ii].set(dij)
        mean = mean + jnp.sum(mu)
    Di = wq @ main ** 2
    return mean, Di, Dij


def rbf_hdmr(u: Float[Array, "n d"], y: Float[Array, " n"], *, order: int = 2, centres: int = 8,
             pair_centres: int = 4, width: float = 1.0, pairs=None,
             weights: Float[Array, " n"] | None = None) -> HDMRResult:
    """Fit a second-order (or first-order, additive) RBF-HDMR surrogate to a sample and
    return its variance-based sensitivity indices (see the module docstring).

    Args:
        u: sample inputs in the unit cube (n, d) — e.g. `DesignSpace.sample` (Latin
            hypercube, as in [Li-yaw]).
        y: outputs (n,); non-finite values (failed designs) are left out.
        order: 1 (additive model, Sᵢⱼ = 0) or 2.
        centres: K, Gaussian centres per variable for the first-order components.
        pair_centres: K₂ per variable of each pair component (K₂² weights per pair).
        width: σ in units of the centre spacing.
        pairs: the (i, j) pairs to model (default: all d(d − 1)/2 for order 2).
        weights: sample weights (n,) ≥ 0 (default 1); e.g. bootstrap counts, so that
            ``jax.vmap(lambda w: rbf_hdmr(u, y, weights=w).total)(W)`` gives bootstrap
            replicates of the indices in one call.

    Returns:
        `HDMRResult`.  Indices are NaN when the surrogate is constant (zero variance).
        Cost: one SVD of the n × p design matrix, p = dK + P K₂².
    """
    u = jnp.asarray(u, jnp.result_type(float))
    y = jnp.asarray(y, u.dtype)
    if u.ndim != 2:
        raise ValueError(f"rbf_hdmr: u must be (n, d), got shape {u.shape}")
    n, d = u.shape
    if y.shape != (n,):
        raise ValueError(f"rbf_hdmr: y must be (n,) = ({n},) (one output; fit several outputs one at a time), "
                         f"got {y.shape}")
    if order not in (1, 2):
        raise ValueError(f"rbf_hdmr: order must be 1 or 2, got {order}")
    if int(centres) < 2 or int(pair_centres) < 2:
        raise ValueError(f"rbf_hdmr: centres and pair_centres must be >= 2, got {centres} and {pair_centres}")
    if not width > 0:
        raise ValueError(f"rbf_hdmr: width must be > 0, got {width}")
    if order == 1:
        pair_list = ()
    elif pairs is None:
        pair_list = tuple(itertools.combinations(range(d), 2))
    else:
        pair_list = tuple(sorted({(min(int(i), int(j)), max(int(i), int(j))) for i, j in pairs}))
        bad = [p for p in pair_list if p[0] == p[1] or not 0 <= p[0] < d or not 0 <= p[1] < d]
        if bad:
            raise ValueError(f"rbf_hdmr: pairs must be distinct indices in [0, {d}), got {bad}")
    w = jnp.ones((n,), u.dtype) if weights is None else jnp.asarray(weights, u.dtype)
    if w.shape != (n,):
        raise ValueError(f"rbf_hdmr: weights must be (n,) = ({n},), got {w.shape}")
    sur, q2, r2, lam, n_valid = _fit(u, y, w, K=int(centres), K2=int(pair_centres), width=float(width),
                                     pairs=pair_list)
    mean, Di, Dij = _anova(sur, d)
    D = jnp.sum(Di) + 0.5 * jnp.sum(Dij)
    ok = D > 0
    Dsafe = jnp.where(ok, D, 1.0)
    S1 = jnp.where(ok, Di / Dsafe, jnp.nan)
    S2 = jnp.where(ok, Dij / Dsafe, jnp.nan)
    return HDMRResult(surrogate=sur, first_order=S1, second_order=S2, total=S1 + jnp.sum(S2, axis=1), mean=mean,
                      variance=D, q2=q2, r2=r2, ridge=lam, n_valid=n_valid)
