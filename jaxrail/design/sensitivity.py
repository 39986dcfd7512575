"""Sensitivity of study outputs to design parameters: global (sample-based Pearson
correlation; variance-based indices by the multiplicative dimensional reduction method,
M-DRM, as in [Bogie-GSA]) and local (exact, normalised gradients).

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

from functools import partial
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from jaxrail.design.space import DesignSpace, latin_hypercube

__all__ = ["pearson", "correlation_ratio", "elasticities", "mdrm", "MDRMResult", "sobol_indices", "SobolResult",
           "saltelli_design", "dgsm", "DGSMResult"]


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
    (Zhang & Pandey 2014, Struct. Safety 51; [Bogie-GSA] eqs. 22–26).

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
        n_points: N, the Gauss points per dimension ([Bogie-GSA]: 9–12).
        cut: the cut centre c in the unit cube (default: the distribution's mean, 1/2).
        distribution: ``"uniform"`` (u ~ U(0, 1), Gauss–Legendre) or ``"normal"``
            (u ~ N(1/2, ``sigma``²), Gauss–Hermite; [Bogie-GSA] uses lognormal parameters, i.e.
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


# ---------------------------------------------------------------------------------------------
# Sobol' indices by Saltelli sampling, and derivative-based global sensitivity measures (DGSM)
# ---------------------------------------------------------------------------------------------

def _to_distribution(q, distribution, sigma):
    """Unit-cube inputs from probabilities q: u = q (``"uniform"``) or u = 1/2 + σ Φ⁻¹(q)
    (``"normal"``, q clipped to [1e-12, 1 − 1e-12])."""
    if distribution == "uniform":
        return q
    if distribution == "normal":
        tiny = 1e-12
        return 0.5 + sigma * jax.scipy.special.ndtri(jnp.clip(q, tiny, 1.0 - tiny))
    raise ValueError(f"distribution must be 'uniform' or 'normal', got {distribution!r}")


_to_distribution_jit = jax.jit(_to_distribution, static_argnums=(1, 2))


def _check_common(n, distribution, sigma, what):
    if int(n) < 2:
        raise ValueError(f"{what}: n must be >= 2, got {n}")
    if distribution not in ("uniform", "normal"):
        raise ValueError(f"{what}: distribution must be 'uniform' or 'normal', got {distribution!r}")
    if not sigma > 0:
        raise ValueError(f"{what}: sigma must be > 0, got {sigma}")


def saltelli_design(a: Float[Array, "n d"], b: Float[Array, "n d"]) -> Float[Array, "n*(d+2) d"]:
    """The Saltelli et al. (2010) design [A; B; A_B⁽¹⁾; …; A_B⁽ᵈ⁾] of two independent base
    samples A and B: A_B⁽ⁱ⁾ is A with its column i taken from B.  Rows k·n … (k+1)·n − 1 of
    the result are A (k = 0), B (k = 1) and A_B⁽ᵏ⁻¹⁾ (k ≥ 2)."""
    a, b = jnp.asarray(a), jnp.asarray(b)
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(f"saltelli_design: A and B must both be (n, d), got {a.shape} and {b.shape}")
    d = a.shape[1]
    ab = jnp.where(jnp.eye(d, dtype=bool)[:, None, :], b[None], a[None])        # (d, n, d)
    return jnp.concatenate([a, b, ab.reshape(-1, d)], axis=0)


def _sobol_estimates(ya, yb, yab, w):
    """First-order (Saltelli 2010, Table 2 (b)) and total (Jansen 1999, Table 2 (f)) indices
    from the outputs at A, B (n, M) and A_B⁽ⁱ⁾ (d, n, M), each row j weighted by w (n, M)
    (0 for a failed row, bootstrap counts for a replicate):

        V   = Var over the 2n points of A and B,
        Sᵢ  = (1/n) Σⱼ f(B)ⱼ (f(A_B⁽ⁱ⁾)ⱼ − f(A)ⱼ) / V,
        Sᵢᵀ = (1/2n) Σⱼ (f(A)ⱼ − f(A_B⁽ⁱ⁾)ⱼ)² / V.

    The caller centres the outputs first (on the mean over all valid rows, as SALib does):
    the first-order estimator is not shift-invariant, and its variance grows with the square
    of the output's mean (a critical speed of 100 ± 5 m/s).  Returns (first (d, M),
    total (d, M), mean (M,), variance (M,)); NaN for fewer than two valid rows or a zero
    variance."""
    nw = jnp.sum(w, axis=0)
    mean = jnp.sum(w * (ya + yb), axis=0) / (2.0 * nw)
    var = jnp.sum(w * ((ya - mean) ** 2 + (yb - mean) ** 2), axis=0) / (2.0 * nw)
    ok = (nw >= 2) & (var > 0)
    v = jnp.where(ok, var, 1.0)
    first = jnp.sum(w * yb * (yab - ya), axis=1) / nw / v
    total = 0.5 * jnp.sum(w * (ya - yab) ** 2, axis=1) / nw / v
    nan = jnp.nan
    return (jnp.where(ok, first, nan), jnp.where(ok, total, nan), jnp.where(nw >= 1, mean, nan),
            jnp.where(nw >= 2, var, nan))


def _bootstrap_counts(key, n: int):
    """Multinomial counts of one bootstrap resample of n rows, (n,)."""
    idx = jax.random.randint(key, (n,), 0, n)
    return jnp.zeros(n, jnp.result_type(float)).at[idx].add(1.0)


def _population(fn, U, what, chunk_size, devices, checkpoint, progress, run_id):
    """fn over the rows of U as one population (`jaxrail.parallel.population_map`)."""
    from jaxrail.parallel import population_map

    return population_map(_call_member, {"fn": fn}, U, chunk_size=chunk_size, devices=devices, progress=progress,
                          label=what, checkpoint=checkpoint, run_id=run_id)


def _call_member(shared, u):
    return jnp.asarray(shared["fn"](u))


def _flat_outputs(y, rows, what):
    y = np.asarray(y, float)
    if y.shape[0] != rows:
        raise ValueError(f"{what}: fn must return one output per design, got shape {y.shape}")
    return y.reshape(rows, -1), y.shape[1:]


def _table(names, columns, heads):
    width = max(9, *(len(nm) for nm in names))
    lines = [f"  {'parameter':<{width}s}" + "".join(f"{h:>25s}" for h in heads)]
    for i, nm in enumerate(names):
        lines.append(f"  {nm:<{width}s}" + "".join(c(i) for c in columns))
    return "\n".join(lines)


class SobolResult(eqx.Module):
    """Variance-based (Sobol') sensitivity indices from `sobol_indices` (NumPy arrays; the
    parameter axis first, then the output axes of ``fn``).

    Attributes:
        names: the parameter names.
        first_order: Sᵢ, the share of the output variance explained by xᵢ alone (Saltelli
            2010 estimator; Monte Carlo noise can make it slightly negative).
        total: Sᵢᵀ, the share involving xᵢ alone or with others (Jansen estimator).
        first_order_ci, total_ci: bootstrap percentile intervals, shape (2, d, ...): the
            lower and upper bounds at ``confidence``.
        mean, variance: of the output over A and B (the valid rows).
        n: base sample size N; evaluations: N (d + 2).
        failed: (N,) True for the rows j whose output at A, B or some A_B⁽ⁱ⁾ was not finite
            (in any output); a row is left out of the estimates of each output it failed in.
        n_valid: valid rows per output (shape of the output).
        confidence: level of the intervals; sampling, distribution: how the sample was drawn.
    """

    names: tuple = eqx.field(static=True)
    first_order: np.ndarray
    total: np.ndarray
    first_order_ci: np.ndarray
    total_ci: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    n: int = eqx.field(static=True)
    evaluations: int = eqx.field(static=True)
    failed: np.ndarray
    n_valid: np.ndarray
    confidence: float = eqx.field(static=True)
    sampling: str = eqx.field(static=True)
    distribution: str = eqx.field(static=True)

    def __repr__(self) -> str:
        from jaxrail._repr import fmt

        head = (f"SobolResult(N={self.n}, {self.evaluations} evaluations, sampling={self.sampling!r}, "
                f"distribution={self.distribution!r}, {int(np.sum(self.failed))} failed rows left out")
        s, st, ci, cit = (np.asarray(x) for x in (self.first_order, self.total, self.first_order_ci, self.total_ci))
        if s.ndim != 1:
            return (head + f", first_order={fmt(s, '.3f')}, total={fmt(st, '.3f')}, "
                    f"variance={fmt(self.variance, '.4g')})")
        pc = f"{100 * self.confidence:g}%"
        cols = [lambda i: f"{s[i]:8.3f} [{ci[0, i]:6.3f}, {ci[1, i]:6.3f}]",
                lambda i: f"{st[i]:8.3f} [{cit[0, i]:6.3f}, {cit[1, i]:6.3f}]"]
        return (head + f", variance={fmt(self.variance, '.4g')})\n"
                + _table(self.names, cols, [f"S_i [{pc}]", f"S_Ti [{pc}]"]))


def sobol_indices(fn: Callable[[Float[Array, " d"]], Array], space: DesignSpace, n: int, *, key=None,
                  sampling: str = "random", sample: Float[Array, "n 2d"] | None = None,
                  distribution: str = "uniform", sigma: float = 1.0 / 6.0, n_bootstrap: int = 200,
                  confidence: float = 0.95, chunk_size: int | None = None, devices=None, checkpoint=None,
                  progress: bool = False, run_id: str | None = None) -> SobolResult:
    """First-order and total Sobol' indices by Monte Carlo on a Saltelli design, with
    bootstrap confidence intervals (Saltelli et al. 2010; Jansen 1999; docs/references.md).

    Two independent N × d samples A and B of the inputs give the N (d + 2) designs A, B and
    A_B⁽ⁱ⁾ (A with column i from B, `saltelli_design`), evaluated as **one population**
    through `jaxrail.parallel.population_map` (one compiled program, sharded over the
    devices, in chunks, resumable with ``checkpoint=``).  Estimators (see
    `_sobol_estimates`): Sᵢ = mean(f(B)(f(A_B⁽ⁱ⁾) − f(A)))/V (Saltelli 2010) and
    Sᵢᵀ = mean((f(A) − f(A_B⁽ⁱ⁾))²)/(2V) (Jansen), V the variance over A and B, with f
    centred on its mean over all the designs (as in SALib; the same indices as SALib's
    `sobol.analyze` on the same sample).  The
    confidence intervals are bootstrap percentiles over ``n_bootstrap`` resamples of the N
    rows (the same rows of A, B and every A_B⁽ⁱ⁾), computed in one `jax.lax.map`.

    The sample is pseudo-random, drawn from ``key``: ``sampling="random"`` (independent
    uniform, the default; the estimators' standard error falls as N^(−1/2)) or ``"lhs"``
    (one Latin hypercube in 2d dimensions, split into A and B).  No quasi-random sequence is
    built in; pass one as ``sample`` (e.g. a scrambled Sobol' sequence from
    ``scipy.stats.qmc.Sobol(2 * d, scramble=True).random(N)``, N a power of two), whose
    errors fall closer to N^(−1).

    Failures: a row j whose output at A, B or any A_B⁽ⁱ⁾ is not finite (a failed design, NaN)
    is flagged in ``failed`` and left out of every estimate (per output), never averaged in;
    indices are NaN for an output with fewer than two valid rows or zero variance.

    Args:
        fn: one design u (d,) in the unit-cube coordinate → a scalar or an array of outputs;
            `jax.vmap`-safe (e.g. ``lambda u: study(space.apply(model, u))``).
        space: the `DesignSpace` (independent inputs; for a ``log=True`` parameter,
            log-uniform / log-normal in θ).
        n: N, the base sample size (cost N (d + 2) evaluations).
        key: `jax.random` key of the sample and the bootstrap (default ``jax.random.key(0)``).
        sampling: ``"random"`` or ``"lhs"`` (ignored with ``sample``).
        sample: optional (N, 2d) probabilities in (0, 1): A = the first d columns, B the rest.
        distribution: ``"uniform"`` (u ~ U(0, 1)) or ``"normal"`` (u ~ N(1/2, ``sigma``²)),
            as for `mdrm`.
        n_bootstrap, confidence: bootstrap resamples and the level of the intervals.
        chunk_size, devices, checkpoint, progress, run_id: for `population_map`.

    Returns:
        `SobolResult`.
    """
    d = space.dimension
    _check_common(n, distribution, sigma, "sobol_indices")
    if int(n_bootstrap) < 1 or not 0 < confidence < 1:
        raise ValueError(f"sobol_indices: need n_bootstrap >= 1 and 0 < confidence < 1, got {n_bootstrap}, "
                         f"{confidence}")
    n = int(n)
    key = jax.random.key(0) if key is None else key
    k_sample, k_boot = jax.random.split(key)
    q, sampling = _probabilities(k_sample, n, 2 * d, sampling, sample, "sobol_indices")
    U = _saltelli_points(q, distribution, float(sigma))
    Y, out_shape = _flat_outputs(_population(fn, U, "sobol_indices", chunk_size, devices, checkpoint, progress,
                                             run_id), U.shape[0], "sobol_indices")
    Y = Y.reshape(d + 2, n, -1)
    valid = np.all(np.isfinite(Y), axis=0)                                   # (n, M)
    out = _sobol_analysis(jnp.asarray(Y), jnp.asarray(valid), k_boot, int(n_bootstrap), float(confidence))
    first, total, ci_s, ci_t, mean, var = (np.asarray(x) for x in out)
    shp = lambda a, lead=(): np.asarray(a).reshape(lead + out_shape)          # noqa: E731
    return SobolResult(names=space.names, first_order=shp(first, (d,)), total=shp(total, (d,)),
                       first_order_ci=shp(ci_s, (2, d)), total_ci=shp(ci_t, (2, d)), mean=shp(mean),
                       variance=shp(var), n=n, evaluations=int(U.shape[0]), failed=~np.all(valid, axis=1),
                       n_valid=shp(np.sum(valid, axis=0)), confidence=float(confidence), sampling=sampling,
                       distribution=distribution)


def _probabilities(key, n, dims, sampling, sample, what):
    """(n, dims) probabilities: drawn from ``key`` by ``sampling``, or the caller's ``sample``."""
    if sample is None:
        if sampling not in ("random", "lhs"):
            raise ValueError(f"{what}: sampling must be 'random' or 'lhs' (or pass sample=), got {sampling!r}")
        return _draw(key, n, dims, sampling), sampling
    q = jnp.asarray(sample, jnp.result_type(float))
    if q.shape != (n, dims):
        raise ValueError(f"{what}: sample must have shape ({n}, {dims}), got {q.shape}")
    if not bool(jnp.all((q >= 0) & (q <= 1))):
        raise ValueError(f"{what}: sample must hold probabilities in [0, 1]")
    return q, "given"


@partial(jax.jit, static_argnums=(1, 2, 3))
def _draw(key, n, dims, sampling):
    """Probabilities (n, dims): independent uniform (``"random"``) or a Latin hypercube."""
    if sampling == "lhs":
        return latin_hypercube(key, n, dims)
    return jax.random.uniform(key, (n, dims), jnp.result_type(float))


@partial(jax.jit, static_argnums=(1, 2))
def _saltelli_points(q, distribution, sigma):
    d = q.shape[1] // 2
    u = _to_distribution(q, distribution, sigma)
    return saltelli_design(u[:, :d], u[:, d:])


@partial(jax.jit, static_argnums=(3,))
def _sobol_analysis(Y, valid, key, n_bootstrap, confidence):
    """Indices, bootstrap percentile intervals, mean and variance from the outputs Y
    (d + 2, n, M) of a Saltelli design (rows not ``valid`` (n, M) left out); one program."""
    d, n = Y.shape[0] - 2, Y.shape[1]
    w = valid.astype(Y.dtype)
    centre = jnp.sum(w * jnp.where(valid, Y, 0.0), axis=(0, 1)) / jnp.maximum((d + 2) * jnp.sum(w, axis=0), 1.0)
    Y = jnp.where(valid, Y - centre, 0.0)        # centred: the first-order estimator is not shift-invariant
    ya, yb, yab = Y[0], Y[1], Y[2:]
    first, total, mean, var = _sobol_estimates(ya, yb, yab, w)

    def replicate(k):
        s, t, _, _ = _sobol_estimates(ya, yb, yab, w * _bootstrap_counts(k, n)[:, None])
        return s, t

    bs, bt = jax.lax.map(replicate, jax.random.split(key, n_bootstrap))
    lo_hi = jnp.asarray([(1.0 - confidence) / 2.0, (1.0 + confidence) / 2.0])
    return first, total, jnp.quantile(bs, lo_hi, axis=0), jnp.quantile(bt, lo_hi, axis=0), mean + centre, var


class DGSMResult(eqx.Module):
    """Derivative-based global sensitivity measures from `dgsm` (NumPy arrays; the parameter
    axis first, then the output axes of ``fn``).  Derivatives are with respect to the
    unit-cube coordinate u (divide ν by (high − low)² for ∂f/∂θ of a linear parameter; a
    ``log=True`` parameter's derivative is ∂f/∂u = ln(high/low) θ ∂f/∂θ).

    Attributes:
        names: the parameter names.
        nu: νᵢ = E[(∂f/∂uᵢ)²] (Sobol' & Kucherenko 2009).
        mean_abs: E|∂f/∂uᵢ| (the derivative analogue of Morris' μ*).
        total_bound: the upper bound on the total Sobol' index, Sᵢᵀ ≤ νᵢ/(π² D) for uniform
            inputs on [0, 1] and Sᵢᵀ ≤ σ² νᵢ / D for normal inputs (the Poincaré constants).
        mean, variance: of the output over the sample (D = variance, the same sample).
        n: sample size (= evaluations of the value and the gradient).
        failed: (n,) True for designs whose output or gradient was not finite (in any
            output); a design is left out of the estimates of each output it failed in.
        n_valid: valid designs per output.
        sampling, distribution, sigma: how the sample was drawn.
    """

    names: tuple = eqx.field(static=True)
    nu: np.ndarray
    mean_abs: np.ndarray
    total_bound: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    n: int = eqx.field(static=True)
    failed: np.ndarray
    n_valid: np.ndarray
    sampling: str = eqx.field(static=True)
    distribution: str = eqx.field(static=True)
    sigma: float = eqx.field(static=True)

    def __repr__(self) -> str:
        from jaxrail._repr import fmt

        head = (f"DGSMResult(n={self.n}, sampling={self.sampling!r}, distribution={self.distribution!r}, "
                f"{int(np.sum(self.failed))} failed designs left out, variance={fmt(self.variance, '.4g')}")
        nu, ma, tb = (np.asarray(x) for x in (self.nu, self.mean_abs, self.total_bound))
        if nu.ndim != 1:
            return head + f", nu={fmt(nu, '.4g')}, total_bound={fmt(tb, '.3f')})"
        cols = [lambda i: f"{nu[i]:25.4g}", lambda i: f"{ma[i]:25.4g}", lambda i: f"{tb[i]:25.3f}"]
        return head + ")\n" + _table(self.names, cols, ["nu = E[(df/du)^2]", "E|df/du|", "S_Ti bound"])


def _call_member_grad(shared, u):
    fn, mode = shared["fn"], shared["mode"]
    jac = jax.jacrev if mode == "reverse" else jax.jacfwd

    def f(v):
        y = jnp.asarray(fn(v))
        return y, y

    J, y = jac(f, has_aux=True)(u)            # J: output shape + (d,)
    return y, J


def dgsm(fn: Callable[[Float[Array, " d"]], Array], space: DesignSpace, n: int, *, key=None,
         sampling: str = "random", sample: Float[Array, "n d"] | None = None, distribution: str = "uniform",
         sigma: float = 1.0 / 6.0, mode: str = "reverse", chunk_size: int | None = None, devices=None,
         checkpoint=None, progress: bool = False, run_id: str | None = None) -> DGSMResult:
    """Derivative-based global sensitivity measures νᵢ = E[(∂f/∂uᵢ)²] from exact gradients,
    with the Sobol'–Kucherenko upper bound on the total index (Sobol' & Kucherenko 2009,
    docs/references.md).

    Each of the n designs gives its output and its whole gradient in one reverse pass
    (``mode="reverse"``, `jax.jacrev`; ``"forward"``: `jax.jacfwd`, d tangents — faster to
    compile for studies that are themselves Jacobians, see `jaxrail.design.minimize`), the
    population vmapped through `jaxrail.parallel.population_map` (one compiled program,
    sharded, resumable with ``checkpoint=``).  The measures cost n gradient evaluations
    instead of the N (d + 2) of `sobol_indices`, and bound the total index from above:

        Sᵢᵀ ≤ νᵢ / (π² D)     for uᵢ ~ U(0, 1),
        Sᵢᵀ ≤ σ² νᵢ / D       for uᵢ ~ N(1/2, σ²),

    D the output variance (estimated from the same sample).  A small bound proves an input
    unimportant (screening); a large one says nothing by itself (the bound is loose for
    strongly non-linear effects).  Rows whose output or gradient is not finite are flagged
    in ``failed`` and left out.

    Args:
        fn: one design u (d,) → a scalar or an array of outputs, differentiable and
            `jax.vmap`-safe.
        space: the `DesignSpace` (independent inputs in the unit-cube coordinate).
        n: number of designs.
        key: `jax.random` key of the sample (default ``jax.random.key(0)``).
        sampling: ``"random"`` (independent uniform probabilities) or ``"lhs"``.
        sample: optional (n, d) probabilities in [0, 1] instead (e.g. a scrambled Sobol'
            sequence).
        distribution, sigma: ``"uniform"`` or ``"normal"`` inputs, as for `mdrm`.
        mode: ``"reverse"`` or ``"forward"`` differentiation.
        chunk_size, devices, checkpoint, progress, run_id: for `population_map`.

    Returns:
        `DGSMResult`.
    """
    d = space.dimension
    _check_common(n, distribution, sigma, "dgsm")
    if mode not in ("reverse", "forward"):
        raise ValueError(f"dgsm: mode must be 'reverse' or 'forward', got {mode!r}")
    key = jax.random.key(0) if key is None else key
    n = int(n)
    q, sampling = _probabilities(key, n, d, sampling, sample, "dgsm")
    u = _to_distribution_jit(q, distribution, float(sigma))
    from jaxrail.parallel import population_map

    y, J = population_map(_call_member_grad, {"fn": fn, "mode": mode}, u, chunk_size=chunk_size, devices=devices,
                          progress=progress, label="dgsm", checkpoint=checkpoint, run_id=run_id)
    y, out_shape = _flat_outputs(y, n, "dgsm")
    J = np.moveaxis(np.asarray(J, float).reshape(n, -1, d), -1, 0)            # (d, n, M)
    valid = np.isfinite(y) & np.all(np.isfinite(J), axis=0)                  # (n, M)
    w = valid.astype(float)
    nw = np.sum(w, axis=0)
    y0, J0 = np.where(valid, y, 0.0), np.where(valid[None], J, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.sum(y0, axis=0) / nw
        var = np.sum(w * (y0 - mean) ** 2, axis=0) / (nw - 1.0)
        nu = np.sum(J0 ** 2, axis=1) / nw
        mean_abs = np.sum(np.abs(J0), axis=1) / nw
        const = 1.0 / np.pi ** 2 if distribution == "uniform" else float(sigma) ** 2
        bound = np.where(var > 0, const * nu / var, np.nan)
    ok = nw >= 2
    nan = lambda a: np.where(ok, a, np.nan)                                    # noqa: E731
    shp = lambda a, lead=(): np.asarray(a).reshape(lead + out_shape)          # noqa: E731
    return DGSMResult(names=space.names, nu=shp(nan(nu), (d,)), mean_abs=shp(nan(mean_abs), (d,)),
                      total_bound=shp(nan(bound), (d,)), mean=shp(np.where(nw >= 1, mean, np.nan)),
                      variance=shp(nan(var)), n=n, failed=~np.all(valid, axis=1), n_valid=shp(nw.astype(int)),
                      sampling=sampling, distribution=distribution, sigma=float(sigma))
