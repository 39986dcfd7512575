"""Linear critical speed: the lowest speed where the least-damped (hunting) mode reaches
a damping ratio ζ = threshold — fast (sweep + Newton on the bordered Hopf system) and
differentiable (implicit-function theorem).

Algorithm (per design, jit/vmap-safe, no Python control flow on traced values):

1. Coarse sweep: eigenvalues of A(v) at ``n_sweep`` speeds spanning the bracket
   (float32 LAPACK by default, with a float64 recheck of the points whose margin is
   within `MIXED_SWEEP_RECHECK` of the threshold); the margin m(v) = min over oscillatory
   modes of (ζ − threshold).  The first grid interval [v_L, v_R] with m(v_L) ≥ 0 > m(v_R)
   brackets the crossing.  m(v_lo) < 0 and "no crossing" are statuses, not NaN.
2. Newton on the complex bordered system, unknowns (φ, λ) ∈ ℂᵐ⁺¹ and v ∈ ℝ::

       (A(v) − λI) φ = 0,     cᴴ φ = 1,     Re λ + κ Im λ = 0,     κ = ζ_t/√(1 − ζ_t²)

   (λ on the ray of damping ratio ζ_t).  Each step factors B = [[A − λI, −φ], [cᴴ, 0]]
   (regular at a simple eigenvalue) once: (dφ, dλ) = z₀ + z₁ dv with z₀ = −B⁻¹r,
   z₁ = −B⁻¹[A'φ; 0], and the real equation fixes dv.  Started from the least-damped
   eigenpair at v_R (inverse iteration) moved to the threshold along its first-order
   speed derivative dλ/dv = wᴴA'φ/wᴴφ; dA/dv from the speed expansion (or autodiff).
3. Accept when the step has converged, v ∈ [v_L, v_R] and the tracked mode is the
   least damped at v (m(v) ≈ 0).  That check uses what the sweep allows: under its own
   assumption (no crossing-and-recovery inside one interval) only modes near the
   threshold or near λ(v_R) at v_R can cross first or be jumped to, so it is skipped when
   there are none, done on the cluster of eigenvalues near λ (block inverse iteration and
   Rayleigh–Ritz; e.g. front/rear bogie hunting) when those are the only ones, and on the
   full spectrum otherwise.  A less-damped mode found there restarts Newton once from
   it; failing that, a guarded Illinois regula falsi on m(v) in [v_L, v_R] (only the
   designs that need it iterate).
4. Gradient: with right/left eigenvectors φ, w at the crossing and
   h(v, θ) = Re λ + ζ_t |λ|, dv/dθ = −(∂h/∂θ)/(∂h/∂v), where ∂λ = wᴴ ∂A φ / wᴴφ.
   This is attached as an implicit (custom) derivative: the solver runs on
   stop-gradient parameters and the returned speed carries the IFT tangent, so
   ``jax.grad``/``jax.jvp`` of the critical speed cost about one Jacobian-vector
   product of A — never differentiation through the iterations.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float, Int

from jaxrail import _linalg as la
from jaxrail._validate import traced_valid
from jaxrail.stability._common import check_model, coordinate_inertia
from jaxrail.stability.linearize import _resolve_x_eq, linearize, state_indices
from jaxrail.stability.sparsity import Sparsity, column_colouring
from jaxrail.stability.modes import (KINDS, _energy, _meta, classify, damping_ratio, eig, kind_codes,
                                     oscillatory)

__all__ = ["CriticalSpeed", "critical_speed", "hopf_margin", "SpeedExpansion", "speed_expansion", "LINEARIZATIONS", "MIXED_SWEEP_RECHECK", "STATUS", "CS_NEWTON", "CS_FALLBACK",
           "CS_NO_CROSSING", "CS_UNSTABLE_AT_LOWER", "CS_NOT_CONVERGED", "CS_NONFINITE", "CS_INVALID_INPUT"]

(CS_NEWTON, CS_FALLBACK, CS_NO_CROSSING, CS_UNSTABLE_AT_LOWER, CS_NOT_CONVERGED, CS_NONFINITE,
 CS_INVALID_INPUT) = range(7)
#: Human-readable status messages, indexed by ``CriticalSpeed.status``.
STATUS = ("converged (Newton on the Hopf system)",
          "converged (regula-falsi fallback)",
          "no crossing in bracket: damped above the threshold at every sweep speed (speed = upper bracket)",
          "below the threshold already at the lower bracket (speed = lower bracket)",
          "not converged (speed = NaN)",
          "non-finite state matrix in the sweep",
          "invalid input (a traced parameter fails a construction check: a mass, inertia or other "
          "strictly positive field not finite and > 0, or an unconverged contact table; speed = NaN)")
_NO_MODE = 10.0   # margin reported when no oscillatory mode qualifies


class CriticalSpeed(eqx.Module):
    """Result of `critical_speed` (fields may carry leading batch axes).

    Attributes:
        speed: critical speed [m/s] (a bound for statuses 2 and 3, see `STATUS`; NaN for the
            failure statuses 4, 5 and 6, as is ``frequency``).
            Differentiable w.r.t. every array leaf of the model (zero tangent unless
            converged).
        frequency: damped frequency of the critical mode [Hz].
        eigenvalue: λ of the critical mode at ``speed`` [1/s].
        mode: its right eigenvector over the chosen states (unit norm).
        kind_code: index into `KINDS` of the critical mode.
        status: see `STATUS` (0 and 1 are converged).
        iterations: Newton iterations (+ fallback iterations).
        bracket: the sweep interval [v_L, v_R] [m/s] holding the crossing.
        threshold: the damping-ratio threshold ζ_t.
        residual: ‖A(v)φ − λφ‖/max(|λ|, 1 s⁻¹) with the exact Jacobian-vector product of
            the rhs at the returned speed (unit φ) [1/s]; statuses 0/1 require ≤ 1e-7
            (float64) / 1e-3 (float32), else status 4.
    """

    speed: Float[Array, ""]
    frequency: Float[Array, ""]
    eigenvalue: Complex[Array, ""]
    mode: Complex[Array, " m"]
    kind_code: Int[Array, ""]
    status: Int[Array, ""]
    iterations: Int[Array, ""]
    bracket: Float[Array, " 2"]
    threshold: Float[Array, ""]
    residual: Float[Array, ""]

    @property
    def converged(self):
        return (self.status == CS_NEWTON) | (self.status == CS_FALLBACK)

    @property
    def kind(self) -> np.ndarray:
        return np.asarray(KINDS, dtype=object)[np.asarray(self.kind_code)]

    @property
    def message(self) -> np.ndarray:
        return np.asarray(STATUS, dtype=object)[np.asarray(self.status)]

    @property
    def speed_kmh(self):
        return self.speed * 3.6

    def __repr__(self) -> str:
        from jaxrail._repr import concrete, fmt

        status = concrete(self.status)
        kinds = concrete(self.kind_code)
        msg = fmt(self.message, "s") if status is not None else fmt(self.status)
        kind = fmt(self.kind, "s") if kinds is not None else fmt(self.kind_code)
        return (f"CriticalSpeed(speed={fmt(self.speed, '.2f', 'm/s')} = {fmt(self.speed_kmh, '.1f', 'km/h')}, "
                f"frequency={fmt(self.frequency, '.3f', 'Hz')}, kind={kind}, threshold ζ={fmt(self.threshold, '.3g')}, "
                f"status={fmt(self.status, 'd')} ({msg}), iterations={fmt(self.iterations, 'd')}, "
                f"bracket={fmt(self.bracket, '.2f', 'm/s')})")


def _stop(tree):
    return jax.tree_util.tree_map(lambda x: jax.lax.stop_gradient(x) if eqx.is_array(x) else x, tree)


def _mode_margins(lam, *, threshold, kinds_ok=None, min_frequency=0.0):
    """ζ − threshold per eigenvalue; 10 for modes that do not qualify (non-oscillatory,
    below ``min_frequency``, or excluded by ``kinds_ok``)."""
    osc = oscillatory(lam) & (jnp.abs(jnp.imag(lam)) >= 2 * jnp.pi * min_frequency)
    if kinds_ok is not None:
        osc = osc & kinds_ok
    return jnp.where(osc, damping_ratio(lam) - threshold, _NO_MODE)


def hopf_margin(lam, *, threshold, kinds_ok=None, min_frequency=0.0):
    """(m, λ*): m = min over qualifying oscillatory modes of ζ − threshold, λ* its eigenvalue.

    ``kinds_ok`` (bool per eigenvalue) restricts the modes; m = 10 when none qualifies."""
    z = _mode_margins(lam, threshold=threshold, kinds_ok=kinds_ok, min_frequency=min_frequency)
    j = jnp.argmin(z)
    return z[j], lam[j]


#: Mixed-precision sweep: sweep points whose float32 margin lies within this distance of
#: the threshold (in damping ratio) are recomputed in float64.
MIXED_SWEEP_RECHECK = 1e-3
#: Eigenvalues closer than this (relative to |λ|) to the least-damped one at v_R make
#: the Newton result be verified by a full eigen-decomposition (possible mode jump).
_NEIGHBOUR_GAP = 0.2
#: Largest cluster (the least-damped eigenvalue and its neighbours) verified by block
#: inverse iteration instead of a full eigen-decomposition.
_CLUSTER = 3


def critical_speed(model, *, threshold: float = 0.0, bracket=(10.0, 200.0), n_sweep: int = 12,
                   states=None, x_eq=None, kinds=None, min_frequency: float = 0.0, newton_steps: int = 16,
                   fallback_steps: int = 60, tol: float | None = None, linearization: str = "fit-velocity",
                   corrections: int = 0, mixed_precision_sweep: bool = True,
                   sparsity: Sparsity | None = None) -> CriticalSpeed:
    """Lowest speed in ``bracket`` where the least-damped mode reaches ζ = ``threshold``.

    Args:
        model: any jaxrail model (``rhs``, ``inputs``, ``layout``).
        threshold: damping-ratio threshold ζ_t (0: the Hopf point; [Loco-hunting] uses 0.05).
        bracket: (v_lo, v_hi) [m/s], 0 < v_lo < v_hi.
        n_sweep: speeds of the coarse sweep (≥ 2); a crossing-and-recovery inside one
            sweep interval can be missed.
        states: as `linearize` (``"lateral"`` for the lateral sub-system; compute with
            `lateral_indices` outside vmap for exactness).
        x_eq: as `linearize` (default: the model's trivial equilibrium).
        kinds: restrict to mode labels (e.g. `HUNTING_KINDS`); costs eigenvectors in the
            sweep.  Default: every oscillatory mode.
        min_frequency: ignore modes below this damped frequency [Hz].
        newton_steps, fallback_steps: iteration limits.
        tol: relative speed tolerance (default 1e-11 in float64, 1e-5 in float32).
        linearization: how the sweep and the Newton iterations get A(v):
            ``"fit-velocity"`` (default) — A(v) = A₀ + A₁/v + A₂v, the columns of the
            velocity states fitted from exact Jacobians at three speeds (v_lo, √(v_lo v_hi),
            v_hi), the other columns from one exact Jacobian (creepages ∝ ẋ/V and
            gyroscopic terms ∝ V·ẋ make this exact for jaxrail models on ideal straight
            track; measured 1e-18 relative on the high-speed car); ``"fit"`` — the same
            form fitted in every column; ``"exact"`` — a Jacobian (and its speed
            derivative) at every sweep point and Newton step.  With either fit, the result
            is then verified on the exact rhs (the residual of the Hopf system with an
            exact Jacobian-vector product; a model outside the assumed form shows as a
            large ``residual`` and status 4) and, with ``corrections`` > 0, corrected.
        corrections: simplified-Newton steps on the exact rhs after the fitted solve
            (exact residual, fitted Jacobian); 0 (default) when the form is exact, 1–2
            for a model close to it.
        mixed_precision_sweep: float64 only — compute the sweep's eigenvalues in float32
            (LAPACK ``sgeev``, ~30 % cheaper than ``dgeev`` at m = 40) and recompute in
            float64 the sweep points whose float32 margin lies within
            `MIXED_SWEEP_RECHECK` of the threshold.  The sweep only brackets the
            crossing; the Newton solve, its verification and the returned speed are
            float64 either way.  ``False``: a float64 sweep.
        sparsity: a `Sparsity` from `jacobian_sparsity` (computed once from a concrete
            model, outside jit/vmap): the fit's Jacobian columns are compressed by a
            colouring.  A pattern that misses a coupling of this model shows as status 4
            (the exact-rhs residual), never as a wrong speed.

    Returns:
        `CriticalSpeed` (jit/vmap-safe; a per-design status; NaN speed and frequency for
        the failure statuses 4–6, never a plausible number).
    """
    check_model(model)
    if not 0.0 <= float(threshold) < 1.0:
        raise ValueError(f"threshold must be in [0, 1), got {threshold}")
    v_lo, v_hi = (float(b) for b in bracket)
    if not (np.isfinite(v_lo) and np.isfinite(v_hi) and 0 < v_lo < v_hi):
        raise ValueError(f"bracket must satisfy 0 < v_lo < v_hi (m/s), got {bracket}")
    if int(n_sweep) < 2:
        raise ValueError(f"n_sweep must be >= 2, got {n_sweep}")
    if linearization not in LINEARIZATIONS:
        raise ValueError(f"linearization must be one of {LINEARIZATIONS}, got {linearization!r}")
    idx = tuple(int(i) for i in state_indices(model, states))
    kinds = None if kinds is None else tuple(kinds if not isinstance(kinds, str) else (kinds,))
    if kinds is not None:
        kind_codes(kinds)
    f64 = jnp.result_type(float) == jnp.float64
    if tol is None:
        tol = 1e-11 if f64 else 1e-5
    x_eq_static = x_eq if (x_eq is None or isinstance(x_eq, str)) else None
    x_eq_array = None if (x_eq is None or isinstance(x_eq, str)) else jnp.asarray(x_eq)
    dtype = jnp.result_type(float)
    # the bracket and the threshold are traced data (not compile-time constants): a widened
    # or new bracket, or another threshold, reuses the compiled program
    return _critical_speed(model, x_eq_array, x_eq_static=x_eq_static, threshold=jnp.asarray(float(threshold)),
                           v_lo=jnp.asarray(v_lo, dtype), v_hi=jnp.asarray(v_hi, dtype), n_sweep=int(n_sweep), idx=idx, kinds=kinds,
                           min_frequency=float(min_frequency), newton_steps=int(newton_steps),
                           fallback_steps=int(fallback_steps), tol=float(tol), linearization=linearization,
                           corrections=int(corrections), res_tol=1e-7 if f64 else 1e-3,
                           mixed=bool(mixed_precision_sweep) and f64,
                           sparsity=None if linearization == "exact" else _check_sparsity(sparsity, idx))


LINEARIZATIONS = ("fit-velocity", "fit", "exact")


def _x_eq(model, args, x_eq_array, x_eq_static):
    return _resolve_x_eq(model, args, x_eq_array if x_eq_array is not None else x_eq_static)


def _columns(model, v, x_eq_array, x_eq_static, rows, cols):
    """Exact ∂rhs[rows]/∂x[cols] at speed v (the other states held at x_eq); the
    ``linearization="exact"`` path (the fits use `_jvp_pairs`)."""
    args = model.inputs(v)
    x0 = _x_eq(model, args, x_eq_array, x_eq_static)
    t0 = jnp.zeros((), x0.dtype)
    jr, jc = jnp.asarray(rows), jnp.asarray(cols)
    f = lambda xs: model.rhs(t0, x0.at[jc].set(xs), args)[jr]  # noqa: E731
    return jax.jacfwd(f)(x0[jc])


def _jvp_states(model, v, x_eq_array, x_eq_static, rows, phi):
    """Exact A(v) φ for complex φ over ``rows`` (two real Jacobian-vector products)."""
    args = model.inputs(v)
    x0 = _x_eq(model, args, x_eq_array, x_eq_static)
    t0 = jnp.zeros((), x0.dtype)
    jr = jnp.asarray(rows)
    f = lambda xs: model.rhs(t0, x0.at[jr].set(xs), args)[jr]  # noqa: E731
    tang = jnp.stack([jnp.real(phi), jnp.imag(phi)]).astype(x0.dtype)
    out = jax.vmap(lambda t: jax.jvp(f, (x0[jr],), (t,))[1])(tang)
    return out[0] + 1j * out[1]


def _block_seeds(m: int, cols: np.ndarray, pattern) -> tuple[np.ndarray, np.ndarray]:
    """Tangents (k, m) in the ``idx`` space that give the Jacobian columns ``cols``, and each
    column's tangent (the colour; one tangent per column without a pattern)."""
    if pattern is None:
        colours = np.arange(cols.size)
    else:
        colours = column_colouring(np.asarray(pattern, dtype=bool))
    seeds = np.zeros((int(colours.max()) + 1, m))
    seeds[colours, cols] = 1.0
    return seeds, colours


def _jvp_pairs(model, speeds, tangents, x_eq_array, x_eq_static, idx):
    """``∂rhs[idx]/∂x[idx] · t`` at each pair of a speed v and a tangent t: speeds (B,),
    tangents (B, m) -> (B, m).  One `vmap`, so the program holds one copy of the rhs's
    forward derivative whatever the mix of speeds and columns."""
    ji = jnp.asarray(idx)

    def one(v, t):
        args = model.inputs(v)
        x0 = _x_eq(model, args, x_eq_array, x_eq_static)
        t0 = jnp.zeros((), x0.dtype)
        f = lambda xs: model.rhs(t0, x0.at[ji].set(xs), args)[ji]  # noqa: E731
        return jax.jvp(f, (x0[ji],), (t.astype(x0.dtype),))[1]

    return jax.vmap(one)(speeds, tangents)


def _speed_fit(model, x_eq_array, x_eq_static, idx, v_lo, v_hi, linearization, dtype, sparsity=None):
    """Coefficients C (3, m, m) with A(v) = C₀ + C₁/v + C₂ v (see `critical_speed`).

    The fitted columns come from exact Jacobians at three speeds, the other columns
    (``linearization="fit-velocity"``: the position and internal states) from one at the
    middle speed: all of them as one batch of Jacobian-vector products (`_jvp_pairs`)."""
    v_lo, v_hi = jnp.asarray(v_lo, dtype), jnp.asarray(v_hi, dtype)   # traced: a new bracket reuses the program
    vf = jnp.stack([v_lo, jnp.sqrt(v_lo * v_hi), v_hi])
    Binv = _inv3(jnp.stack([jnp.ones(3, dtype), 1.0 / vf, vf], axis=1))   # rows: speeds
    m = idx.size
    if linearization == "fit":
        cols = np.arange(m)
    else:
        kinds = model.layout.kinds
        cols = np.asarray([j for j, i in enumerate(idx) if kinds[i] == "velocity"], dtype=int)
    rest = np.setdiff1d(np.arange(m), cols)
    block = (lambda c: None) if sparsity is None else (lambda c: sparsity.block(idx, idx[c]))  # noqa: E731
    # (speed, tangent) pairs: the fitted block's tangents at each of the three speeds, then
    # the rest's at the middle speed
    pieces, speeds, tangents = [], [], []
    for c, at in ((cols, vf), (rest, vf[1:2])):
        if not c.size:
            continue
        seeds, colours = _block_seeds(m, c, block(c))
        start = sum(len(t) for t in tangents)
        for v in at:
            speeds.append(jnp.full(len(seeds), v, dtype))
            tangents.append(seeds)
        pieces.append((c, colours, block(c), start, len(seeds), len(at)))
    out = _jvp_pairs(model, jnp.concatenate(speeds), jnp.asarray(np.concatenate(tangents), dtype),
                     x_eq_array, x_eq_static, idx)
    C = jnp.zeros((3, m, m), dtype)
    for c, colours, pattern, start, k, n_speeds in pieces:
        prods = out[start:start + k * n_speeds].reshape(n_speeds, k, m)      # (speed, colour, row)
        J = jnp.swapaxes(prods[:, jnp.asarray(colours)], 1, 2)              # (speed, row, column)
        if pattern is not None:
            J = jnp.where(jnp.asarray(np.asarray(pattern, dtype=bool)), J, jnp.zeros((), dtype))
        if n_speeds == 3:
            C = C.at[:, :, c].set(jnp.einsum("kj,jrc->krc", Binv, J))
        else:
            C = C.at[0, :, c].set(J[0].T)
    return C


def _inv3(M):
    """Inverse of a 3 x 3 matrix by its adjugate (no LAPACK call: safe under vmap on CPU)."""
    (a, b, c), (d, e, f), (g, h, i) = M
    adj = jnp.stack([jnp.stack([e * i - f * h, c * h - b * i, b * f - c * e]),
                     jnp.stack([f * g - d * i, a * i - c * g, c * d - a * f]),
                     jnp.stack([d * h - e * g, b * g - a * h, a * e - b * d])])
    return adj / (a * adj[0, 0] + b * adj[1, 0] + c * adj[2, 0])


def _check_sparsity(sparsity, idx):
    if sparsity is None:
        return None
    if not isinstance(sparsity, Sparsity):
        raise TypeError(f"sparsity must be a jaxrail.stability.Sparsity (from jacobian_sparsity), got "
                        f"{type(sparsity).__name__}")
    missing = set(int(i) for i in idx) - set(sparsity.states)
    if missing:
        raise ValueError(f"sparsity: states {sorted(missing)} are not among the pattern's states; compute it "
                         f"with the same states=")
    return sparsity


class SpeedExpansion(eqx.Module):
    """The state matrix as an explicit function of speed, A(v) = C₀ + C₁/v + C₂·v.

    Attributes:
        coefficients: C with shape (3, m, m) (units of A times 1, m/s and s/m).
    """

    coefficients: Float[Array, "3 m m"]

    def __call__(self, v) -> Float[Array, "... m m"]:
        """A at speed(s) v [m/s] (scalar or any shape; the matrices are the trailing axes)."""
        C = self.coefficients
        v = jnp.asarray(v, C.dtype)[..., None, None]
        return C[0] + C[1] / v + C[2] * v

    def derivative(self, v) -> Float[Array, "... m m"]:
        """dA/dv [A per m/s]."""
        C = self.coefficients
        v = jnp.asarray(v, C.dtype)[..., None, None]
        return C[2] - C[1] / (v * v)


def speed_expansion(model, bracket=(10.0, 200.0), *, states=None, x_eq=None,
                    columns: str = "velocity", sparsity: Sparsity | None = None) -> SpeedExpansion:
    """Fit A(v) = C₀ + C₁/v + C₂·v from exact Jacobians at v_lo, √(v_lo v_hi) and v_hi.

    jaxrail models on ideal straight track have exactly this form: creepages are ẋ/V and
    the gyroscopic moments ∝ V·ẋ, so only the columns of the velocity states depend on
    speed.  ``columns="velocity"`` fits those columns at the three speeds and takes the
    others from one Jacobian (≈ 1.6 Jacobians of cost instead of 3); ``"all"`` fits every
    column.  A root locus over speed then costs one expansion per design plus the
    eigenvalues.  Verify the form for a new model with `linearize` at another speed
    (`critical_speed` does this itself through its exact-rhs residual).

    Args:
        model: any jaxrail model; ``states`` and ``x_eq`` as `linearize`.
        bracket: (v_lo, v_hi) [m/s], 0 < v_lo < v_hi (the fit speeds).
        columns: ``"velocity"`` or ``"all"``.
        sparsity: a `Sparsity` from `jacobian_sparsity` (computed once, outside
            jit/vmap): the Jacobian columns are compressed by a colouring (the lateral
            high-speed car: 17 velocity columns in 6 tangents, 23 others in 8).

    Returns:
        `SpeedExpansion` (jit/vmap/grad-safe).
    """
    check_model(model)
    v_lo, v_hi = (float(b) for b in bracket)
    if not (np.isfinite(v_lo) and np.isfinite(v_hi) and 0 < v_lo < v_hi):
        raise ValueError(f"bracket must satisfy 0 < v_lo < v_hi (m/s), got {bracket}")
    if columns not in ("velocity", "all"):
        raise ValueError(f"columns must be 'velocity' or 'all', got {columns!r}")
    idx = np.asarray(state_indices(model, states), dtype=int)
    x_eq_static = x_eq if (x_eq is None or isinstance(x_eq, str)) else None
    x_eq_array = None if (x_eq is None or isinstance(x_eq, str)) else jnp.asarray(x_eq)
    C = _speed_fit(model, x_eq_array, x_eq_static, idx, v_lo, v_hi,
                   "fit-velocity" if columns == "velocity" else "fit", jnp.result_type(float),
                   _check_sparsity(sparsity, idx))
    return SpeedExpansion(C)


class _IFTData(eqx.Module):
    v: Array
    phi: Array
    w: Array
    wphi: Array
    h_v: Array
    use: Array
    zt: Array


@eqx.filter_custom_jvp
def _ift_speed(model, data, *, x_eq_array, x_eq_static, idx):
    return data.v


@_ift_speed.def_jvp
def _ift_speed_jvp(primals, tangents, *, x_eq_array, x_eq_static, idx):
    """dv = −dh/h_v with dh = Re(wᴴ dA φ)/wᴴφ + ζ_t d|λ|: one forward derivative of the
    Jacobian-vector product A(v*) φ w.r.t. the parameters (no differentiation through
    the iterations)."""
    model, data = primals
    t_model, _ = tangents
    v = data.v
    if t_model is None:
        return v, jnp.zeros_like(v)
    diff, static = eqx.partition(model, eqx.is_inexact_array)
    t_diff = jax.tree_util.tree_map(lambda p, t: None if p is None else (jnp.zeros_like(p) if t is None else t),
                                    diff, t_model, is_leaf=lambda x: x is None)
    phi, w, wphi, zt = data.phi, data.w, data.wphi, data.zt

    def h_of(d):
        Aphi = _jvp_states(eqx.combine(d, static), v, x_eq_array, x_eq_static, np.asarray(idx), phi)
        lam = jnp.vdot(w, Aphi) / wphi
        return jnp.real(lam) + zt * jnp.abs(lam)

    _, dh = jax.jvp(h_of, (diff,), (t_diff,))
    return v, jnp.where(data.use, -dh / data.h_v, jnp.zeros_like(dh))


@eqx.filter_jit
def _critical_speed(model, x_eq_array, *, x_eq_static, threshold, v_lo, v_hi, n_sweep, idx, kinds, min_frequency,
                    newton_steps, fallback_steps, tol, linearization, corrections, res_tol, mixed, sparsity):
    idx = np.asarray(idx, dtype=int)
    dtype = jnp.result_type(float)
    cdtype = jnp.result_type(dtype, jnp.complex64)
    zt = threshold          # traced and weakly typed (as the Python float it was): float32 sweeps stay float32
    kappa = zt / jnp.sqrt(1.0 - zt * zt)
    rot = (-kappa + 1j).astype(cdtype)                 # λ = ω·rot on the threshold ray
    meta = _meta(model, idx)
    codes = None if kinds is None else jnp.asarray(kind_codes(kinds))
    msg = _stop(model)
    xa = None if x_eq_array is None else jax.lax.stop_gradient(x_eq_array)
    inertia = jax.lax.stop_gradient(coordinate_inertia(model))

    if linearization == "exact":
        def A_of(v):
            return _columns(msg, v, xa, x_eq_static, idx, idx)

        def A_dA(v):
            return jax.jvp(A_of, (v,), (jnp.ones_like(v),))
    else:
        C = _speed_fit(msg, xa, x_eq_static, idx, v_lo, v_hi, linearization, dtype, sparsity)

        def A_of(v):
            return C[0] + C[1] / v + C[2] * v

        def A_dA(v):
            return A_of(v), C[2] - C[1] / (v * v)

    def exact_Aphi(v, phi):
        return _jvp_states(msg, v, xa, x_eq_static, idx, phi)

    def spectrum(A, where=None):
        """(eigenvalues, qualifying mask by mode kind or None)."""
        if codes is None:
            return la.eigvals(A, where=where).astype(cdtype), None
        lam, V = la.eig(A, where=where)
        lam, V = lam.astype(cdtype), V.astype(cdtype)
        V = V / jnp.linalg.norm(V, axis=0, keepdims=True)
        e, amp = _energy(lam, V, meta, inertia)
        return lam, jnp.isin(classify(lam, e, amp, meta), codes)

    def margin(A, where=None):
        # ``where``: members that need it (the others skip the LAPACK call; see _linalg)
        lam, ok = spectrum(A, where=where)
        return hopf_margin(lam, threshold=zt, kinds_ok=ok, min_frequency=min_frequency)

    def sweep_point(A, low=False, where=None):
        """(m, λ*, check): the margin, its eigenvalue and how a Newton result started
        from λ* must be verified — 0: not at all (no other mode within
        MIXED_SWEEP_RECHECK of the threshold, none within _NEIGHBOUR_GAP·|λ*| of λ*);
        1: on the cluster of eigenvalues near λ* (at most _CLUSTER − 1 neighbours, no
        other mode near the threshold; e.g. the front and rear bogie hunting modes);
        2: on the full spectrum."""
        lam, ok = spectrum(A.astype(jnp.float32) if low else A, where=where)
        z = _mode_margins(lam, threshold=zt, kinds_ok=ok, min_frequency=min_frequency)
        j = jnp.argmin(z)
        others = jnp.arange(z.shape[0]) != j
        close = others & (jnp.imag(lam) > 0) & (jnp.abs(lam - lam[j]) < _NEIGHBOUR_GAP * jnp.abs(lam[j]))
        far_low = others & ~close & (z < MIXED_SWEEP_RECHECK)
        n_close = jnp.sum(close)
        full = jnp.any(far_low) | (n_close > _CLUSTER - 1) | (codes is not None)
        return z[j], lam[j], jnp.where(full, 2, jnp.where(n_close > 0, 1, 0)).astype(jnp.int32)

    def sweep_margin(A, where=None):
        if not mixed:
            return sweep_point(A, where=where)
        m32, l32, c32 = sweep_point(A, low=True, where=where)
        redo = jnp.abs(m32) < MIXED_SWEEP_RECHECK
        m64, l64, c64 = sweep_point(A, where=redo if where is None else redo & where)
        return jnp.where(redo, m64, m32), jnp.where(redo, l64, l32), jnp.where(redo, c64, c32)

    def cluster_margin(A, lam_c, phi_c, where=None):
        """(m, λ) over the _CLUSTER eigenvalues of A nearest ``lam_c``: block inverse
        iteration from [φ_c, two fixed vectors] (3 steps, Gram–Schmidt) and Rayleigh–Ritz."""
        shift = lam_c + 1e-7 * (1 + jnp.abs(lam_c)) * (1 + 1j)
        lu = la.lu_factor(A.astype(cdtype) - shift * eye, where=where)
        ramp = jnp.arange(m_dim, dtype=dtype)
        Q = jnp.stack([phi_c.astype(cdtype), jnp.ones(m_dim, cdtype),
                       jnp.cos(2.0 * ramp).astype(cdtype) + 1j * jnp.sin(3.0 * ramp)][:_CLUSTER], 1)

        def orthonormal(Z):
            cols = []
            for i in range(Z.shape[1]):
                q = Z[:, i]
                for _ in range(2):          # twice is enough (Giraud et al. 2005)
                    for c in cols:
                        q = q - jnp.vdot(c, q) * c
                n = jnp.linalg.norm(q)
                cols.append(q / jnp.where(n > 0, n, 1.0))
            return jnp.stack(cols, 1)

        Q = orthonormal(Q)
        for _ in range(3):
            Q = orthonormal(la.lu_solve(lu, Q, where=where))
        H = jnp.conj(Q).T @ (A.astype(cdtype) @ Q)
        mu = la.eigvals(H, where=where)
        z = _mode_margins(mu, threshold=zt, min_frequency=min_frequency)
        z = jnp.where(jnp.isfinite(z), z, _NO_MODE)
        j = jnp.argmin(z)
        return z[j], mu[j]

    # ---- 1. sweep
    vs = jnp.linspace(v_lo, v_hi, int(n_sweep), dtype=dtype)
    As = jax.vmap(A_of)(vs)
    finite = jnp.all(jnp.isfinite(As))
    As = jnp.where(finite, As, 0.0)
    ms, lams, crowded = jax.vmap(sweep_margin)(As)
    unstable = ms < 0
    first = jnp.argmax(unstable)
    any_unstable = jnp.any(unstable)
    k = jnp.maximum(first, 1)
    vL, vR = vs[k - 1], vs[k]
    mL, mR, lamR = ms[k - 1], ms[k], lams[k]
    # Under the sweep's own assumption (no mode crosses and recovers inside one interval)
    # the only mode crossing in [v_L, v_R] is the least-damped one at v_R, and Newton
    # started on it converges to its crossing; its result is verified only against the
    # modes that could cross first or be jumped to: none, the cluster near λ(v_R), or
    # (another mode near the threshold elsewhere) the full spectrum.
    check = crowded[k]
    m_dim = As.shape[-1]
    eye = jnp.eye(m_dim, dtype=cdtype)

    # ---- 2. start: inverse iteration for the eigenvector at v_R
    def inverse_vectors(A, lam, where=None):
        shift = lam + 1e-9 * (1 + jnp.abs(lam)) * (1 + 1j)
        lu = la.lu_factor(A.astype(cdtype) - shift * eye, where=where)
        b = jnp.ones(m_dim, cdtype) / np.sqrt(m_dim)
        phi = b
        for _ in range(2):
            phi = la.lu_solve(lu, phi, where=where)
            phi = phi / jnp.linalg.norm(phi)
        w = b
        for _ in range(2):
            w = la.lu_solve(lu, w, trans=2, where=where)
            w = w / jnp.linalg.norm(w)
        ok = jnp.all(jnp.isfinite(phi)) & jnp.all(jnp.isfinite(w))
        return jnp.where(ok, phi, b), jnp.where(ok, w, b)

    def two_sided(w, M, phi):
        """wᴴMφ/wᴴφ: with M = A the two-sided Rayleigh quotient, with M = ∂A the eigenvalue
        derivative ∂λ (w, φ left and right eigenvectors)."""
        wphi = jnp.vdot(w, phi)
        return jnp.vdot(w, M.astype(cdtype) @ phi) / jnp.where(jnp.abs(wphi) > 0, wphi, 1.0)

    def ray(z):
        """Re z + κ Im z: zero for λ on the threshold ray (Im λ > 0)."""
        return jnp.real(z) + kappa * jnp.imag(z)

    # start: the least-damped eigenpair at v_R (inverse iteration) moved along its
    # first-order speed derivative dλ/dv = wᴴA'φ/wᴴφ to the threshold ray
    A_R, dA_R = A_dA(vR)
    phi0, w0 = inverse_vectors(A_R, lamR)
    dlam0 = two_sided(w0, dA_R, phi0)
    g_v = ray(dlam0)
    dv0 = -ray(lamR) / jnp.where(g_v != 0, g_v, 1.0)
    pred = jnp.isfinite(dv0) & (g_v != 0) & (vR + dv0 >= vL) & (vR + dv0 <= vR)
    v0 = jnp.where(pred, vR + dv0, vR)
    lam0 = jnp.where(pred, lamR + dlam0 * dv0, lamR)

    def bordered_step(A, dA, phi, lam, c, Aphi=None, where=None, dv_max=None):
        """Newton step on the complex bordered system: unknowns (φ, λ) ∈ ℂᵐ⁺¹ and v ∈ ℝ,
        equations (A(v) − λI)φ = 0, cᴴφ = 1 and g(λ) = Re λ + κ Im λ = 0 (λ on the
        threshold ray).  B = [[A − λI, −φ], [cᴴ, 0]] is regular at a simple eigenvalue;
        with z₀ = −B⁻¹r and z₁ = −B⁻¹[A'φ; 0] the step is (dφ, dλ) = z₀ + z₁ dv, and the
        real equation for g fixes dv: one complex (m+1) LU per step.  ``Aphi``: an exact
        A(v)φ for the residual (simplified Newton); ``dv_max``: clip |dv| first."""
        M = A.astype(cdtype) - lam * eye
        B = jnp.concatenate([jnp.concatenate([M, -phi[:, None]], 1),
                             jnp.concatenate([jnp.conj(c), jnp.zeros(1, cdtype)])[None]], 0)
        r1 = (M @ phi) if Aphi is None else (Aphi - lam * phi)
        r = jnp.concatenate([r1, (jnp.vdot(c, phi) - 1.0)[None]])
        s = jnp.concatenate([dA.astype(cdtype) @ phi, jnp.zeros(1, cdtype)])
        z = -la.lu_solve(la.lu_factor(B, where=where), jnp.stack([r, s], 1), where=where)
        z0, z1 = z[:, 0], z[:, 1]
        g1 = ray(z1[-1])
        dv = -(ray(lam) + ray(z0[-1])) / jnp.where(g1 != 0, g1, 1.0)
        good = jnp.all(jnp.isfinite(z0)) & jnp.all(jnp.isfinite(z1)) & jnp.isfinite(dv) & (g1 != 0)
        dv = jnp.where(good, dv if dv_max is None else jnp.clip(dv, -dv_max, dv_max), 0.0)
        dz = jnp.where(good, z0 + z1 * dv, 0.0)
        return dz[:-1], dz[-1], dv, good

    def newton_body(carry):
        phi, lam, v, it, done, ok, c = carry
        A, dA = A_dA(v)
        # steps in v are limited to the bracket width (a generous neighbourhood)
        dphi, dlam, dv, good = bordered_step(A, dA, phi, lam, c, where=~done, dv_max=vR - vL)
        phi_n, lam_n, v_n = phi + dphi, lam + dlam, jnp.clip(v + dv, 0.5 * vL, 2.0 * vR)
        conv = good & (jnp.abs(dv) <= tol * jnp.abs(v_n)) & (jnp.abs(dlam) <= 1e3 * tol * jnp.abs(lam_n) + 1e-300)
        return phi_n, lam_n, v_n, it + 1, conv | ~good, good, c

    def newton_cond(carry):
        return (carry[3] < newton_steps) & ~carry[4]

    def newton(phi_s, lam_s, v_s, skip):
        phi_s = phi_s.astype(cdtype)
        init = (phi_s, lam_s.astype(cdtype), v_s, jnp.zeros((), jnp.int32), skip, jnp.array(True),
                phi_s / jnp.vdot(phi_s, phi_s))
        phi_N, lam_N, v_N, it_N, done_N, good_N, _ = jax.lax.while_loop(newton_cond, newton_body, init)
        om_N = jnp.imag(lam_N)
        A_N = A_of(v_N)
        m_eig, lam_eig = margin(A_N, where=~skip & (check == 2))
        m_cl, lam_cl = cluster_margin(A_N, lam_N, phi_N, where=~skip & (check == 1))
        m_at = jnp.where(check == 2, m_eig, jnp.where(check == 1, m_cl, damping_ratio(lam_N) - zt))
        lam_at = jnp.where(check == 2, lam_eig, jnp.where(check == 1, lam_cl, lam_N))
        slack = 1e-9 * vR
        ok = (done_N & good_N & (v_N >= vL - slack) & (v_N <= vR + slack) & (jnp.abs(m_at) <= 1e-6)
              & (om_N > 0))
        return om_N, v_N, it_N, ok, m_at, lam_at

    # ---- 3. Newton, accepted when converged inside [vL, vR] and least damped there; when
    # another mode is less damped at the converged speed (near-degenerate bogie modes),
    # restart once from that mode.
    searching = any_unstable & (first > 0) & finite

    def pass_cond(carry):
        return jnp.any(carry[0] < 2) & jnp.any(carry[-1])

    def pass_body(carry):
        npass, phi_s, lam_s, v_s, om_N, v_N, it_N, ok, active = carry
        om_n, v_n, it_n, ok_n, m_at, lam_at = newton(phi_s, lam_s, v_s, ~active)
        again = active & ~ok_n & (m_at < 0) & (v_n >= vL) & (v_n <= vR) & (npass < 1)
        phi_r, _ = inverse_vectors(A_of(v_n), lam_at, where=again)
        upd = active
        return (npass + 1, jnp.where(again, phi_r, phi_s), jnp.where(again, lam_at, lam_s),
                jnp.where(again, v_n, v_s), jnp.where(upd, om_n, om_N), jnp.where(upd, v_n, v_N),
                it_N + jnp.where(active, it_n, 0), jnp.where(upd, ok_n, ok), again)

    carry0 = (jnp.zeros((), jnp.int32), phi0.astype(cdtype), lam0, v0, jnp.abs(jnp.imag(lamR)), vR,
              jnp.zeros((), jnp.int32), jnp.array(False), searching)
    _, _, _, _, om_N, v_N, it_N, newton_ok, _ = jax.lax.while_loop(pass_cond, pass_body, carry0)
    newton_ok = newton_ok & searching
    need_fb = searching & ~newton_ok

    # Illinois regula falsi on the margin in [vL, vR]
    def fb_body(carry):
        a, b, fa, fb, lam_a, lam_b, side, it, done = carry
        x = (a * fb - b * fa) / jnp.where(fb != fa, fb - fa, 1.0)
        x = jnp.where((x > a) & (x < b), x, 0.5 * (a + b))
        fx, lx = margin(A_of(x), where=~done)
        left = jnp.sign(fx) == jnp.sign(fa)
        a_n, fa_n = jnp.where(left, x, a), jnp.where(left, fx, jnp.where(side == 1, 0.5 * fa, fa))
        b_n, fb_n = jnp.where(left, b, x), jnp.where(left, jnp.where(side == -1, 0.5 * fb, fb), fx)
        lam_a_n, lam_b_n = jnp.where(left, lx, lam_a), jnp.where(left, lam_b, lx)
        side_n = jnp.where(left, -1, 1).astype(jnp.int32)
        conv = (b_n - a_n <= 4 * tol * b_n) | (fx == 0)
        return a_n, b_n, fa_n, fb_n, lam_a_n, lam_b_n, side_n, it + 1, conv

    def fb_cond(carry):
        return (carry[7] < fallback_steps) & ~carry[8]

    fb_init = (vL, vR, mL, mR, lams[k - 1], lamR, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), ~need_fb)
    a_F, b_F, fa_F, fb_F, la_F, lb_F, _, it_F, done_F = jax.lax.while_loop(fb_cond, fb_body, fb_init)
    pick_a = jnp.abs(fa_F) < jnp.abs(fb_F)
    v_F, lam_F = jnp.where(pick_a, a_F, b_F), jnp.where(pick_a, la_F, lb_F)

    v_star = jnp.where(newton_ok, v_N, v_F)
    lam_s = jnp.where(newton_ok, om_N * rot, lam_F)
    status = jnp.where(newton_ok, CS_NEWTON, jnp.where(done_F, CS_FALLBACK, CS_NOT_CONVERGED))
    status = jnp.where(any_unstable & (first == 0), CS_UNSTABLE_AT_LOWER, status)
    status = jnp.where(~any_unstable, CS_NO_CROSSING, status)
    status = jnp.where(~finite, CS_NONFINITE, status).astype(jnp.int32)
    v_star = jnp.where(status == CS_UNSTABLE_AT_LOWER, v_lo, jnp.where(status == CS_NO_CROSSING, v_hi, v_star))
    lam_s = jnp.where(status == CS_UNSTABLE_AT_LOWER, lams[0], jnp.where(status == CS_NO_CROSSING, lams[-1], lam_s))
    v_star = jnp.where(jnp.isfinite(v_star), v_star, v_lo)
    converged = (status == CS_NEWTON) | (status == CS_FALLBACK)

    # ---- 4. corrections on the exact rhs (simplified Newton: exact residual A(v)φ by a
    # Jacobian-vector product, the fitted Jacobian), then the verified residual
    if linearization != "exact" and int(corrections) > 0:
        phi, _ = inverse_vectors(A_of(v_star), lam_s)
        lam, v, c = lam_s, v_star, phi / jnp.vdot(phi, phi)
        for _ in range(int(corrections)):
            A, dA = A_dA(v)
            dphi, dlam, dv, good = bordered_step(A, dA, phi, lam, c, Aphi=exact_Aphi(v, phi))
            upd = converged & good
            phi = jnp.where(upd, phi + dphi, phi)
            lam = jnp.where(upd, lam + dlam, lam)
            v = jnp.where(upd, jnp.clip(v + dv, 0.5 * v_lo, 2.0 * v_hi), v)
        v_star = v
        lam_s = jnp.where(converged, jnp.abs(jnp.imag(lam)) * rot, lam_s)
    A_s, dA_s = A_dA(v_star)
    phi, w = inverse_vectors(A_s, lam_s)
    # statuses 2-5 report the sweep eigenvalue: refine it (two-sided Rayleigh quotient;
    # the mixed-precision sweep has float32 accuracy)
    rq = two_sided(w, A_s, phi)
    lam_s = jnp.where(converged | ~jnp.isfinite(rq), lam_s, rq)
    res = jnp.linalg.norm(exact_Aphi(v_star, phi) - lam_s * phi) / jnp.maximum(jnp.abs(lam_s), 1.0)
    res = jnp.where(jnp.isfinite(res), res, jnp.inf)
    status = jnp.where(converged & (res > res_tol), CS_NOT_CONVERGED, status).astype(jnp.int32)
    # the construction checks on traced leaves (eager calls raised on them already)
    valid = traced_valid(model)
    status = jnp.where(valid, status, CS_INVALID_INPUT).astype(jnp.int32)
    converged = converged & (res <= res_tol) & valid

    # ---- 5. speed derivative and the implicit derivative w.r.t. the model leaves
    wphi = jnp.vdot(w, phi)
    wphi = jnp.where(jnp.abs(wphi) > 0, wphi, 1.0)
    dlam_dv = two_sided(w, dA_s, phi)
    absl = jnp.where(jnp.abs(lam_s) > 0, jnp.abs(lam_s), 1.0)
    h_v = jnp.real(dlam_dv) + zt * jnp.real(jnp.conj(lam_s) * dlam_dv) / absl
    use = converged & jnp.isfinite(h_v) & (jnp.abs(h_v) > 0)
    h_v = jnp.where(use, h_v, 1.0)
    data = jax.lax.stop_gradient(_IFTData(v=v_star, phi=phi, w=w, wphi=wphi, h_v=h_v, use=use, zt=zt))
    speed = _ift_speed(model, data, x_eq_array=xa, x_eq_static=x_eq_static, idx=tuple(int(i) for i in idx))

    # mode label of the critical mode
    e, amp = _energy(lam_s[None], phi[:, None], meta, inertia)
    kcode = classify(lam_s[None], e, amp, meta)[0]
    # failure statuses (4 not converged, 5 non-finite, 6 invalid input) report NaN, never a
    # plausible speed
    failed = (status == CS_NOT_CONVERGED) | (status == CS_NONFINITE) | (status == CS_INVALID_INPUT)
    speed = jnp.where(failed, jnp.asarray(jnp.nan, speed.dtype), speed)
    freq = jnp.abs(jnp.imag(lam_s)) / (2 * jnp.pi)
    freq = jnp.where(failed, jnp.asarray(jnp.nan, freq.dtype), freq)
    return CriticalSpeed(speed=speed, frequency=freq, eigenvalue=lam_s,
                         mode=phi, kind_code=kcode, status=status, iterations=(it_N + it_F).astype(jnp.int32),
                         bracket=jnp.stack([vL, vR]), threshold=jnp.asarray(zt, dtype), residual=res)
