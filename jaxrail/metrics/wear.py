"""Wear indices: the wear number Tγ ([EMU-wear] eq. 1), the energy wear index
Γ_W ([Bogie-GSA] eq. 12) and the hollow wear index HWI with its window wear
numbers ([EMU-wear] eqs. 2-5), exact and smooth.

Wear number
-----------
`wear_number` Tγ = |Tx γx + Ty γy| per wheel and instant [N = J/m].  With
Kalker's convention (forces on the wheel oppose the creepages, as in
`jaxrail.contact.creep`) both products are <= 0, so this equals
``CreepForces.wear_number`` = −(Fx ξ + Fy η).

Energy wear index ([Bogie-GSA] eq. 12)
-----------------------------------
Γ_W = sqrt( 1/(t_f − t_0) ∫ (|Fξ vξ| + |Fη vη| + |M φ|)² dt ): the rms over
the record of the frictional power per unit rolling speed [N] (multiply by
the speed for W: ``speed=``).  The integral is the trapezoidal rule.

Hollow wear index ([EMU-wear] §3.2)
---------------------------------
From a series of contact positions y_i on the wheel [m] and wear numbers
T_i [N] (one wheel, or several wheels' series concatenated):

1. percentage filtering: keep y_i within [P_0.15(y), P_99.85(y)]; the
   contact bandwidth is Y_max − Y_min = P_99.85 − P_0.15;
2. windows of 0.5 mm on the wheel: the fixed grid
   e_k = y_range[0] + k·window (k = 0..n_bins), samples outside
   ``y_range`` are ignored (widen it if the contact band leaves it);
3. P(Y_k) = n_k/N (N = number of kept samples, so Σ P = 1),
   T̄(Y_k) = Σ_{i in k} T_i / n_k, WWN(Y_k) = P(Y_k)·T̄(Y_k) = Σ_{i in k} T_i / N;
4. HWI = max_k WWN(Y_k) / (Y_max − Y_min)  [N/m].

`hollow_wear_index` is the exact (histogram) form.
`hollow_wear_index_smooth` replaces the hard window membership by
differences of logistic steps of width ``width`` (m), the percentage filter
by logistic steps at the two percentiles, and the maximum by the Boltzmann
soft maximum Σ_k w_k WWN_k, w = softmax(WWN/β) with β = ``softmax_rel``·s,
s = Σ WWN²/Σ WWN a smooth WWN scale (between the mean and the maximum).  It is C∞ in the wear numbers and,
between the percentiles' order-statistic switches, in the positions; it
tends to the exact index as ``width``, ``softmax_rel`` → 0 (tested).  Each
sample touches only the windows within ±(20 width + window) of it (its
membership beyond is below e^-20), so memory stays O(n_samples).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from jaxrail._smooth import smooth_abs
from jaxrail.metrics.filters import percentile

__all__ = [
    "wear_number",
    "frictional_power",
    "energy_wear_index",
    "HWIResult",
    "hollow_wear_index",
    "hollow_wear_index_smooth",
    "HWI_WINDOW",
    "HWI_Y_RANGE",
]

#: [EMU-wear]'s window width on the wheel [m].
HWI_WINDOW = 0.5e-3
#: default wheel coordinate range covered by the windows [m] (tape circle at 0, flange negative).
HWI_Y_RANGE = (-0.04, 0.04)


def wear_number(Tx: ArrayLike, Ty: ArrayLike, gamma_x: ArrayLike, gamma_y: ArrayLike) -> Array:
    """Tγ = |Tx γx + Ty γy| [N] ([EMU-wear] eq. 1), elementwise."""
    return jnp.abs(jnp.asarray(Tx) * jnp.asarray(gamma_x) + jnp.asarray(Ty) * jnp.asarray(gamma_y))


def frictional_power(Fx: ArrayLike, Fy: ArrayLike, Mz: ArrayLike, xi: ArrayLike, eta: ArrayLike,
                     phi: ArrayLike, *, speed: ArrayLike | None = None, eps: float = 0.0) -> Array:
    """|Fξ vξ| + |Fη vη| + |M φ| ([Bogie-GSA] eq. 10 with absolute values) [N], times ``speed`` [W].

    ``eps > 0`` uses the smooth |x| ≈ sqrt(x² + eps²) − eps (width eps in N).
    """
    ab = (lambda v: smooth_abs(v, eps)) if eps > 0 else jnp.abs
    p = ab(jnp.asarray(Fx) * xi) + ab(jnp.asarray(Fy) * eta) + ab(jnp.asarray(Mz) * phi)
    return p if speed is None else p * speed


def energy_wear_index(Fx: ArrayLike, Fy: ArrayLike, Mz: ArrayLike, xi: ArrayLike, eta: ArrayLike,
                      phi: ArrayLike, dt: float, *, speed: ArrayLike | None = None, eps: float = 0.0) -> Array:
    """[Bogie-GSA] eq. 12: Γ_W = rms over the record of the frictional power (trapezoidal rule).

    All inputs are 1-D time series of one contact (forces on the wheel [N, N m],
    creepages [-, -, 1/m]); ``dt`` [s].  Units N (J/m), or W with ``speed``.
    """
    p = frictional_power(Fx, Fy, Mz, xi, eta, phi, speed=speed, eps=eps)
    if p.ndim != 1 or p.shape[0] < 2:
        raise ValueError(f"energy_wear_index needs 1-D series of >= 2 samples, got shape {p.shape}")
    p2 = p * p
    mean = (jnp.sum(p2) - 0.5 * (p2[0] + p2[-1])) / (p.shape[0] - 1)  # trapezoid / (t_f - t_0)
    return jnp.sqrt(mean)


class HWIResult(eqx.Module):
    """Hollow wear index and its window quantities ([EMU-wear] eqs. 2-5).

    Attributes:
        value: HWI = max WWN / bandwidth [N/m].
        wwn: window wear number WWN(Y_k) per window [N].
        probability: P(Y_k) per window.
        mean_wear: T̄(Y_k) per window [N] (0 for empty windows).
        bandwidth: Y_max − Y_min = P_99.85 − P_0.15 of the positions [m].
        y_min, y_max: the two percentiles [m].
        edges: window edges [m], ``n_bins + 1``.
    """

    value: Array
    wwn: Array
    probability: Array
    mean_wear: Array
    bandwidth: Array
    y_min: Array
    y_max: Array
    edges: Array


def _grid(window, y_range):
    if window <= 0:
        raise ValueError(f"window must be > 0, got {window}")
    lo, hi = float(y_range[0]), float(y_range[1])
    if not hi > lo:
        raise ValueError(f"y_range must be increasing, got {y_range}")
    nb = int(round((hi - lo) / window))
    if nb < 1:
        raise ValueError("y_range narrower than one window")
    return lo, nb


def _inputs(y, wear):
    y, wear = jnp.asarray(y), jnp.asarray(wear)
    if y.ndim != 1 or y.shape != wear.shape:
        raise ValueError(f"y and wear must be 1-D of equal length, got {y.shape}, {wear.shape}")
    dtype = jnp.result_type(y.dtype, wear.dtype, float)
    return y.astype(dtype), wear.astype(dtype)


def hollow_wear_index(y: ArrayLike, wear: ArrayLike, *, window: float = HWI_WINDOW,
                      y_range=HWI_Y_RANGE, q=(0.15, 99.85)) -> HWIResult:
    """[EMU-wear]'s hollow wear index, exact histogram form.

    Args:
        y: contact positions on the wheel [m], 1-D (any number of samples).
        wear: wear number Tγ at those samples [N].
        window: window width on the wheel [m] (0.5 mm).
        y_range: wheel coordinate range split into windows (static).
        q: percentiles [%] of the percentage filter / bandwidth.

    A record whose contact position never moves (e.g. a `ContactTable.from_conicity`
    table, whose contact stays on the tape circle) has bandwidth 0 and HWI = inf: the
    index is undefined there, and an optimiser treats the design as infeasible.
    """
    y, wear = _inputs(y, wear)
    lo, nb = _grid(window, y_range)
    y_min, y_max = percentile(y, q[0]), percentile(y, q[1])
    k = jnp.floor((y - lo) / window).astype(jnp.int32)
    keep = (y >= y_min) & (y <= y_max) & (k >= 0) & (k < nb)
    kk = jnp.where(keep, k, nb)  # dump bin
    w = keep.astype(y.dtype)
    counts = jax.ops.segment_sum(w, kk, num_segments=nb + 1)[:nb]
    sums = jax.ops.segment_sum(w * wear, kk, num_segments=nb + 1)[:nb]
    n_kept = jnp.maximum(jnp.sum(w), 1.0)
    prob = counts / n_kept
    mean_wear = jnp.where(counts > 0, sums / jnp.where(counts > 0, counts, 1.0), 0.0)
    wwn = sums / n_kept
    bandwidth = y_max - y_min
    value = jnp.max(wwn) / bandwidth
    edges = lo + window * jnp.arange(nb + 1, dtype=y.dtype)
    return HWIResult(value=value, wwn=wwn, probability=prob, mean_wear=mean_wear, bandwidth=bandwidth,
                     y_min=y_min, y_max=y_max, edges=edges)


def hollow_wear_index_smooth(y: ArrayLike, wear: ArrayLike, *, window: float = HWI_WINDOW,
                             y_range=HWI_Y_RANGE, q=(0.15, 99.85), width: float | None = None,
                             softmax_rel: float = 0.01) -> HWIResult:
    """Differentiable hollow wear index (soft windows, soft percentage filter, soft maximum).

    Args:
        y, wear, window, y_range, q: as `hollow_wear_index`.
        width: logistic width of window membership and of the percentage filter
            [m] (static); default window/10.
        softmax_rel: soft-maximum temperature relative to the WWN scale Σ WWN²/Σ WWN
            (0 = hard max).

    Returns:
        `HWIResult` (``probability``, ``mean_wear``, ``wwn`` are the soft versions).
    """
    y, wear = _inputs(y, wear)
    lo, nb = _grid(window, y_range)
    tau = window / 10.0 if width is None else float(width)
    if tau <= 0:
        raise ValueError(f"width must be > 0, got {width}")
    y_min, y_max = percentile(y, q[0]), percentile(y, q[1])
    sig = jax.nn.sigmoid
    keep = sig((y - y_min) / tau) * sig((y_max - y) / tau)
    # a sample's membership outside the windows k0 - reach .. k0 + reach is below sigmoid(-20)
    reach = int(math.ceil(20.0 * tau / window)) + 1
    k0 = jnp.floor((y - lo) / window).astype(jnp.int32)
    counts = jnp.zeros((nb + 1,), y.dtype)
    sums = jnp.zeros((nb + 1,), y.dtype)
    for j in range(-reach, reach + 1):
        k = k0 + j
        e_lo = lo + window * k.astype(y.dtype)
        m = sig((y - e_lo) / tau) - sig((y - e_lo - window) / tau)
        valid = (k >= 0) & (k < nb)
        kk = jnp.where(valid, k, nb)
        wm = jnp.where(valid, m * keep, 0.0)
        counts = counts + jax.ops.segment_sum(wm, kk, num_segments=nb + 1)
        sums = sums + jax.ops.segment_sum(wm * wear, kk, num_segments=nb + 1)
    counts, sums = counts[:nb], sums[:nb]
    n_kept = jnp.sum(keep)
    prob = counts / n_kept
    mean_wear = sums / jnp.maximum(counts, 1e-300 if y.dtype == jnp.float64 else 1e-30)
    wwn = sums / n_kept
    if softmax_rel > 0:
        # temperature: softmax_rel times a smooth WWN scale (energy-weighted mean, between mean and max)
        scale = jnp.sum(wwn * wwn) / jnp.maximum(jnp.sum(wwn), jnp.finfo(wwn.dtype).tiny)
        beta = softmax_rel * jnp.where(scale > 0, scale, 1.0)
        soft = jnp.sum(jax.nn.softmax(wwn / beta) * wwn)
    else:
        soft = jnp.max(wwn)
    bandwidth = y_max - y_min
    edges = lo + window * jnp.arange(nb + 1, dtype=y.dtype)
    return HWIResult(value=soft / bandwidth, wwn=wwn, probability=prob, mean_wear=mean_wear,
                     bandwidth=bandwidth, y_min=y_min, y_max=y_max, edges=edges)
