"""Eigen-analysis of the linearised vehicle: eigenvalues, damping ratios, frequencies,
mode shapes, energy shares by body and DOF, and a mode classifier.

Sign convention (DESIGN.md): damping ratio ζ = −Re(λ)/|λ|, positive = damped; damped
frequency f = |Im λ|/2π [Hz].  [EMU-wear] and [Li-yaw] print Re(λ)/|λ| (= −ζ).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float, Int

from jaxrail import _linalg as la
from jaxrail.stability._common import _gate, check_model, check_speed, coordinate_inertia
from jaxrail.stability.linearize import _linearize, linearize, state_indices

__all__ = ["Modes", "modes", "eig", "min_damping_ratio", "classify", "KINDS", "HUNTING_KINDS",
           "kind_codes", "damping_ratio", "frequency", "oscillatory"]

#: Mode labels; ``Modes.kind_code`` indexes this tuple.
KINDS = ("overdamped", "wheelset_kinematic", "bogie_hunting", "carbody_hunting", "carbody_lateral",
         "carbody_yaw", "carbody_roll", "vertical", "other")
#: The hunting family ([EMU-wear]: primary = carbody hunting, secondary = bogie hunting).
HUNTING_KINDS = ("wheelset_kinematic", "bogie_hunting", "carbody_hunting")

#: Classifier thresholds (docs/stability.md).
CARBODY_HUNTING_RATIO = 0.5   # wheelset lateral amplitude / carbody lateral amplitude
BOGIE_FRAME_SHARE = 0.25      # frame share of the (wheelset + frame) energy for "bogie_hunting"
CARBODY_YAW_ARM = 9.0         # m, converts carbody yaw to lateral displacement at the bogies
CARBODY_ROLL_ARM = 1.0        # m, converts carbody roll to lateral displacement
_OSC_TOL = 1e-8


def kind_codes(kinds) -> tuple[int, ...]:
    """Integer codes of the labels ``kinds`` (ValueError for an unknown label)."""
    if isinstance(kinds, str):
        kinds = (kinds,)
    out = []
    for k in kinds:
        if k not in KINDS:
            raise ValueError(f"unknown mode kind {k!r}; kinds are {KINDS}")
        out.append(KINDS.index(k))
    return tuple(out)


def damping_ratio(lam: Array) -> Array:
    """ζ = −Re λ/|λ| (1 for λ = 0 is avoided: returns 1 there)."""
    a = jnp.abs(lam)
    return jnp.where(a > 0, -jnp.real(lam) / jnp.where(a > 0, a, 1.0), 1.0)


def frequency(lam: Array) -> Array:
    """Damped frequency |Im λ|/2π [Hz]."""
    return jnp.abs(jnp.imag(lam)) / (2 * jnp.pi)


def oscillatory(lam: Array) -> Array:
    """True for the upper member (Im λ > 0) of each complex-conjugate pair."""
    return jnp.imag(lam) > _OSC_TOL * jnp.abs(lam)


# ---------------------------------------------------------------------------- eigensolver
@jax.custom_jvp
def eig(A: Float[Array, "m m"]):
    """(eigenvalues, right eigenvectors) of a real matrix; eigenvalues differentiable.

    The tangent of each eigenvalue is wᵢᴴ dA vᵢ (w = rows of V⁻¹), exact for distinct
    eigenvalues; eigenvectors are treated as constants by differentiation.
    """
    lam, V = la.eig(A)
    return lam, V


@eig.defjvp
def _eig_jvp(primals, tangents):
    (A,), (dA,) = primals, tangents
    lam, V = la.eig(A)
    W = la.inv(V)
    dlam = jnp.einsum("ij,jk,ki->i", W, dA.astype(V.dtype), V)
    return (lam, V), (dlam, jnp.zeros_like(V))


# ---------------------------------------------------------------------------- energy & kind
class _Meta(eqx.Module):
    """Static bookkeeping: how the chosen states map onto generalised coordinates."""

    coord_names: tuple = eqx.field(static=True)
    coord_bodies: tuple = eqx.field(static=True)
    coord_dofs: tuple = eqx.field(static=True)
    vel_pos: tuple = eqx.field(static=True)   # position in the chosen states of each coordinate's velocity (-1 absent)
    pos_pos: tuple = eqx.field(static=True)   # position of the coordinate itself (-1 absent)
    coord_index: tuple = eqx.field(static=True)   # index of the coordinate in the layout's coordinate list


def _meta(model, idx: np.ndarray) -> _Meta:
    lay = model.layout
    where = {int(s): p for p, s in enumerate(idx)}
    pos = lay.select(kind="position")
    names, bodies, dofs, vp, pp, ci = [], [], [], [], [], []
    for c, i in enumerate(pos):
        b, d = lay.bodies[i], lay.dofs[i]
        vel = lay.index(f"{b}.{d}_dot") if f"{b}.{d}_dot" in lay.names else -1
        p_v, p_p = where.get(vel, -1), where.get(int(i), -1)
        if p_v < 0 and p_p < 0:
            continue
        names.append(f"{b}.{d}"); bodies.append(b); dofs.append(d); vp.append(p_v); pp.append(p_p); ci.append(c)
    return _Meta(tuple(names), tuple(bodies), tuple(dofs), tuple(vp), tuple(pp), tuple(ci))


def _velocity_amplitudes(lam, V, meta: _Meta):
    """|q̇_i| of each coordinate for each mode, shape (m_modes, n_coord)."""
    cols = []
    for p_v, p_p in zip(meta.vel_pos, meta.pos_pos):
        cols.append(jnp.abs(V[p_v, :]) if p_v >= 0 else jnp.abs(lam) * jnp.abs(V[p_p, :]))
    return jnp.stack(cols, axis=-1)


def _energy(lam, V, meta: _Meta, inertia):
    """Kinetic-energy shares ½ mᵢ|q̇ᵢ|² / Σ, shape (m_modes, n_coord); rows sum to 1."""
    u = _velocity_amplitudes(lam, V, meta)
    m = inertia[jnp.asarray(meta.coord_index)]
    e = m * u ** 2
    tot = jnp.sum(e, axis=-1, keepdims=True)
    return jnp.where(tot > 0, e / jnp.where(tot > 0, tot, 1.0), 1.0 / e.shape[-1]), u


def _mask(meta: _Meta, *, body_kind=None, dof=None):
    out = []
    for b, d in zip(meta.coord_bodies, meta.coord_dofs):
        ok = (body_kind is None or b.rstrip("0123456789") == body_kind) and (dof is None or d in dof)
        out.append(ok)
    return np.asarray(out, dtype=bool)


def classify(lam: Complex[Array, " m"], energy: Float[Array, "m c"], amplitude: Float[Array, "m c"],
             meta: _Meta) -> Int[Array, " m"]:
    """Kind code per mode (index into `KINDS`); rules in docs/stability.md.

    1. |Im λ| ≤ 1e-8 |λ|: ``overdamped``.
    2. Vertical (z, theta) energy > lateral (y, phi, psi) energy: ``vertical``.
    3. Carbody energy ≥ wheelset and ≥ frame energy: ``carbody_hunting`` when the largest
       wheelset lateral amplitude is ≥ 0.5 × the carbody lateral amplitude
       √(y² + (9 m·ψ)² + (1 m·φ)²); otherwise ``carbody_lateral`` / ``carbody_yaw`` /
       ``carbody_roll`` by the carbody DOF with the largest energy.
    4. Otherwise (wheelsets/frames dominate): ``bogie_hunting`` when the frames hold
       ≥ 25 % of the wheelset + frame energy, else ``wheelset_kinematic``.
    """
    f32 = energy.dtype
    W, F, C = (jnp.asarray(_mask(meta, body_kind=k), f32) for k in ("wheelset", "frame", "carbody"))
    lat = jnp.asarray(_mask(meta, dof=("y", "phi", "psi")), f32)
    vert = jnp.asarray(_mask(meta, dof=("z", "theta")), f32)
    Ew, Ef, Ec = energy @ W, energy @ F, energy @ C
    Elat, Evert = energy @ lat, energy @ vert
    wy = _mask(meta, body_kind="wheelset", dof=("y",))
    cy, cpsi, cphi = (_mask(meta, body_kind="carbody", dof=(d,)) for d in ("y", "psi", "phi"))
    zero = jnp.zeros(amplitude.shape[:-1], f32)
    aw = jnp.max(jnp.where(wy, amplitude, 0.0), axis=-1) if wy.any() else zero

    def pick(mask):
        return jnp.sum(jnp.where(mask, amplitude, 0.0), axis=-1) if mask.any() else zero

    ac = jnp.sqrt(pick(cy) ** 2 + (CARBODY_YAW_ARM * pick(cpsi)) ** 2 + (CARBODY_ROLL_ARM * pick(cphi)) ** 2)
    e_cy, e_cpsi, e_cphi = (energy @ jnp.asarray(m, f32) for m in (cy, cpsi, cphi))
    cb_dof = jnp.argmax(jnp.stack([e_cy, e_cpsi, e_cphi], -1), axis=-1)
    cb_kind = jnp.asarray([KINDS.index("carbody_lateral"), KINDS.index("carbody_yaw"),
                           KINDS.index("carbody_roll")])[cb_dof]
    carbody_hunting = aw >= CARBODY_HUNTING_RATIO * jnp.where(ac > 0, ac, jnp.inf)
    code_c = jnp.where(carbody_hunting, KINDS.index("carbody_hunting"), cb_kind)
    code_b = jnp.where(Ef >= BOGIE_FRAME_SHARE * (Ew + Ef), KINDS.index("bogie_hunting"),
                       KINDS.index("wheelset_kinematic"))
    has_bogie = (Ew + Ef) > 0
    code = jnp.where((Ec >= Ew) & (Ec >= Ef) & (Ec > 0), code_c,
                     jnp.where(has_bogie, code_b, KINDS.index("other")))
    code = jnp.where(Evert > Elat, KINDS.index("vertical"), code)
    osc = jnp.abs(jnp.imag(lam)) > _OSC_TOL * jnp.abs(lam)
    return jnp.where(osc, code, KINDS.index("overdamped")).astype(jnp.int32)


# ---------------------------------------------------------------------------- results
class Modes(eqx.Module):
    """Modal analysis at one operating point (fields may carry leading batch axes).

    Attributes:
        eigenvalues: λ [1/s], complex, shape (m,), sorted by damping ratio (least damped
            first; of a conjugate pair the member with Im λ > 0 first).
        damping_ratio: ζ = −Re λ/|λ| (positive = damped).
        frequency: damped frequency |Im λ|/2π [Hz].
        eigenvectors: right eigenvectors as columns, shape (m, m) over the chosen states
            (``states``), unit 2-norm, phase such that the largest-energy coordinate's
            velocity component is real positive.
        energy: kinetic-energy shares ½ mᵢ|q̇ᵢ|²/Σ per mode and coordinate, shape
            (m, n_coord) (coordinates in ``coordinates``); rows sum to 1.
        kind_code: index into `KINDS` per mode; ``kind`` gives the labels.
        upper: True for modes with Im λ > 0 and for real modes (one of each pair).
        speed: the forward speed [m/s].
        states: names of the states of the system.
        coordinates: names of the coordinates in ``energy``.
    """

    eigenvalues: Complex[Array, " m"]
    damping_ratio: Float[Array, " m"]
    frequency: Float[Array, " m"]
    eigenvectors: Complex[Array, "m m"]
    energy: Float[Array, "m c"]
    kind_code: Int[Array, " m"]
    upper: Bool[Array, " m"]
    speed: Float[Array, ""]
    states: tuple = eqx.field(static=True)
    coordinates: tuple = eqx.field(static=True)

    @property
    def kind(self) -> np.ndarray:
        """Mode labels (numpy array of str, same shape as ``kind_code``)."""
        return np.asarray(KINDS, dtype=object)[np.asarray(self.kind_code)]

    def __repr__(self) -> str:
        """Speed and the least-damped modes (one of each conjugate pair), with their values."""
        from jaxrail._repr import concrete, fmt

        z, f, k, up = (concrete(a) for a in (self.damping_ratio, self.frequency, self.kind_code, self.upper))
        head = f"Modes(speed={fmt(self.speed, '.2f', 'm/s')}, {len(self.states)} states"
        if any(a is None for a in (z, f, k, up)) or z.ndim != 1:
            return head + f", damping_ratio={fmt(self.damping_ratio, '.4f')}, frequency={fmt(self.frequency, '.3f', 'Hz')})"
        rows = [f"    ζ = {z[i]:+.4f}  f = {f[i]:7.3f} Hz  {KINDS[int(k[i])]}" for i in np.flatnonzero(up)[:6]]
        more = f"\n    … {int(up.sum()) - len(rows)} more" if int(up.sum()) > len(rows) else ""
        return head + ", least damped first:\n" + "\n".join(rows) + more + ")"

    def energy_by_body(self) -> dict[str, np.ndarray]:
        """{body: share} summed over that body's coordinates (each shape (..., m))."""
        e = np.asarray(self.energy)
        out: dict[str, np.ndarray] = {}
        for j, c in enumerate(self.coordinates):
            b = c.split(".")[0]
            out[b] = out.get(b, 0.0) + e[..., j]
        return out

    def energy_by_dof(self) -> dict[str, np.ndarray]:
        """{dof: share} summed over all bodies (each shape (..., m))."""
        e = np.asarray(self.energy)
        out: dict[str, np.ndarray] = {}
        for j, c in enumerate(self.coordinates):
            d = c.split(".")[1]
            out[d] = out.get(d, 0.0) + e[..., j]
        return out

    def select(self, kinds=HUNTING_KINDS) -> np.ndarray:
        """Boolean mask of the upper modes whose label is in ``kinds``."""
        codes = np.asarray(kind_codes(kinds))
        return np.isin(np.asarray(self.kind_code), codes) & np.asarray(self.upper)

    def least_damped(self, kinds=HUNTING_KINDS) -> int:
        """Index of the least-damped upper mode among ``kinds`` ([EMU-wear]'s THMM for the
        hunting kinds); -1 if there is none.  Unbatched results only."""
        mask = self.select(kinds)
        if not mask.any():
            return -1
        z = np.where(mask, np.asarray(self.damping_ratio), np.inf)
        return int(np.argmin(z))


def _analyse(A, lam, V, speed, meta: _Meta, inertia, state_names) -> Modes:
    V = V / jnp.linalg.norm(V, axis=0, keepdims=True)
    energy, amp = _energy(lam, V, meta, inertia)
    # phase: largest-energy coordinate's velocity component real positive
    k = jnp.argmax(energy, axis=-1)
    vp = jnp.asarray([p if p >= 0 else q for p, q in zip(meta.vel_pos, meta.pos_pos)])
    comp = V[vp[k], jnp.arange(V.shape[1])]
    V = V * (jnp.conj(comp) / jnp.where(jnp.abs(comp) > 0, jnp.abs(comp), 1.0))[None, :]
    code = classify(lam, energy, amp, meta)
    zeta, freq = damping_ratio(lam), frequency(lam)
    order = jnp.lexsort((-jnp.imag(lam), zeta))
    upper = jnp.imag(lam) >= -_OSC_TOL * jnp.abs(lam)
    return Modes(eigenvalues=lam[order], damping_ratio=zeta[order], frequency=freq[order],
                 eigenvectors=V[:, order], energy=energy[order], kind_code=code[order], upper=upper[order],
                 speed=jnp.asarray(speed), states=state_names, coordinates=meta.coord_names)


def modes(model, speed, x_eq=None, *, args=None, states=None) -> Modes:
    """Eigenvalues, damping ratios, frequencies, mode shapes, energy shares and kinds.

    Args:
        model, speed, x_eq, args, states: as `linearize` (``states="lateral"`` for the
            lateral-only configuration).

    Returns:
        `Modes` (jit/vmap-safe; ``kind`` labels are read outside jit from ``kind_code``).
        Eigenvalues are differentiable (see `eig`); use `min_damping_ratio` for
        gradients of a damping objective.
    """
    check_model(model)
    idx = state_indices(model, states)
    if args is None:
        check_speed(speed)
        if isinstance(speed, (int, float, np.ndarray, np.generic)):
            speed = jnp.asarray(speed, dtype=jnp.result_type(float))   # traced, not static: no recompiles
        args = model.inputs(speed)
    return _gate(model, args, _modes(model, args, x_eq, tuple(int(i) for i in idx)))  # traced invalid: NaN


@eqx.filter_jit
def _modes(model, args, x_eq, idx):
    idx = np.asarray(idx, dtype=int)
    A = _linearize(model, args, x_eq, tuple(int(i) for i in idx))   # ungated: modes() gates its result
    lam, V = eig(A)
    meta = _meta(model, idx)
    names = tuple(model.layout.names[i] for i in idx)
    return _analyse(A, lam, jax.lax.stop_gradient(V), args.speed_at(0.0), meta, coordinate_inertia(model), names)


def min_damping_ratio(model, speed, x_eq=None, *, args=None, states=None, kinds=None,
                      min_frequency: float = 0.0) -> Float[Array, ""]:
    """ζ of the least-damped oscillatory mode (optionally among ``kinds``), differentiable.

    The [Li-yaw] objectives ζ_low / ζ_high are this at the two conicities.  The mode
    choice is discrete (no gradient); the value's gradient is the exact eigenvalue
    derivative of the chosen mode.  Returns 1.0 when no mode qualifies, NaN when an
    eigenvalue is not finite (e.g. a traced invalid parameter or speed: `linearize`), so a
    failed design never reads as "well damped".
    """
    m = modes(model, speed, x_eq, args=args, states=states)
    ok = m.upper & (jnp.imag(m.eigenvalues) > _OSC_TOL * jnp.abs(m.eigenvalues)) & (m.frequency >= min_frequency)
    if kinds is not None:
        ok = ok & jnp.isin(m.kind_code, jnp.asarray(kind_codes(kinds)))
    zeta = jnp.min(jnp.where(ok, m.damping_ratio, 1.0))
    return jnp.where(jnp.all(jnp.isfinite(m.eigenvalues)), zeta, jnp.asarray(jnp.nan, zeta.dtype))
