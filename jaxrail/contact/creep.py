"""Tangential creep-force laws: Kalker linear, Shen-Hedrick-Elkins, Polach,
Vermeulen-Johnson and FASTSIM, behind one call interface.

Every law is an ``equinox.Module``; its numeric parameters (mu, kA, kS, ...)
are array leaves (differentiable, vmappable), switches and grid sizes are
static.  All laws are called the same way::

    law = Polach(mu=0.4)
    out = law(creepages=(xi, eta, phi), normal_load=N, a=a, b=b, G=G, nu=nu)
    out.Fx, out.Fy, out.Mz, out.wear_number, out.dissipation, out.power(V)

Sign conventions
----------------
* Creepages are the rigid slip velocity of the **wheel relative to the rail**
  at the contact, divided by the rolling speed V: longitudinal xi (along the
  rolling direction x), lateral eta (y), spin phi [1/m] (relative angular
  velocity about the contact normal divided by V).
* ``Fx, Fy`` [N] and ``Mz`` [N m] are the tangential forces and the spin
  moment **exerted on the wheel by the rail**, in the contact frame; they
  oppose the creepage (Kalker's convention, REFERENCES.md §3.1)::

      Fx = -f11 xi,  Fy = -f22 eta - f23 phi,  Mz = f23 eta - f33 phi

  in the linear range (f_ij from `jaxrail.contact.kalker.creep_coefficients`).
* At a normal load N <= 0 (lift-off) the forces vanish: the saturating laws are bounded
  by mu softplus(N) (~1e-3 N), KalkerLinear, which does not saturate, is gated to zero.
* ``a`` is the contact semi-axis along the rolling direction, ``b`` the
  lateral one (`jaxrail.contact.hertz.hertz_ellipse`).

By-products for wear and energy indices: ``wear_number`` T-gamma =
-(Fx xi + Fy eta) [N] and ``dissipation`` = -(Fx xi + Fy eta + Mz phi) [N]
(frictional work per metre rolled; >= 0 for every law here), ``power(V)`` =
dissipation * V [W].

Smoothness at zero creepage
---------------------------
Direction cosines use the smooth norm sqrt(s_1^2 + s_2^2 + eps^2) with
``eps`` (static, dimensionless creepage, default 1e-9), so there is no 0/0
anywhere and the laws are C-infinity in the creepages (SHE and VJ: C2 at the
saturation point, where their cubic reaches mu N with zero first and second
derivative).  The smoothing changes the slope at zero creepage by
O(eps/s_char) ~ 1e-7 relative (s_char ~ 1e-3, the characteristic creepage).
Lift-off (traced N < 0) is handled by a softplus of width ``load_eps`` [N].
"""

from __future__ import annotations

import abc

from typing import ClassVar, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail._smooth import smooth_max, softplus
from jaxrail.contact.fastsim import fastsim_normalized, uniform_strips
from jaxrail.contact.hertz import STEEL_G, STEEL_NU, elliptic_integrals
from jaxrail.contact.kalker import NU_SCHEMES, kalker_coefficients

__all__ = [
    "CreepForces",
    "CreepLaw",
    "KalkerLinear",
    "ShenHedrickElkins",
    "Polach",
    "VermeulenJohnson",
    "Fastsim",
    "vermeulen_johnson_coefficients",
]


class CreepForces(NamedTuple):
    """Result of a creep law (forces on the wheel from the rail, contact frame).

    Attributes:
        Fx: longitudinal creep force [N].
        Fy: lateral creep force [N].
        Mz: spin moment about the contact normal [N m].
        wear_number: T-gamma = -(Fx xi + Fy eta) [N] (= J/m).
        dissipation: -(Fx xi + Fy eta + Mz phi) [N]: frictional work per metre.
    """

    Fx: Array
    Fy: Array
    Mz: Array
    wear_number: Array
    dissipation: Array

    def power(self, speed: ArrayLike) -> Array:
        """Frictional power dissipated in the contact [W] at rolling speed [m/s]."""
        return self.dissipation * jnp.asarray(speed)


def _is_concrete(*xs) -> bool:
    leaves = jax.tree_util.tree_leaves(xs)
    return not any(isinstance(x, jax.core.Tracer) for x in leaves)


def _positive(name, owner):
    def check(v):
        if _is_concrete(v):
            arr = np.asarray(v)
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"{owner}.{name} must be finite and > 0, got {arr}")
        else:   # traced: a status through jaxrail._validate.traced_valid
            from jaxrail._validate import note_traced
            x = jnp.asarray(v)
            note_traced(jnp.isfinite(x) & (x > 0))
    return check


def _as_float(x):
    return jnp.asarray(x, dtype=jnp.result_type(float, x))


class CreepLaw(eqx.Module):
    """Base class: validation, broadcasting and by-products; subclasses give `_forces`."""

    _needs_kalker: ClassVar[bool] = True
    _blocked: ClassVar[bool] = True  # large batches evaluated in cache-sized blocks
    _load_gate: ClassVar[bool] = False  # forces set to 0 where the raw normal load is <= 0

    def __call__(
        self,
        creepages,
        normal_load: ArrayLike,
        a: ArrayLike,
        b: ArrayLike,
        G: ArrayLike = STEEL_G,
        nu: ArrayLike = STEEL_NU,
        mu: ArrayLike | None = None,
        speed: ArrayLike | None = None,
        kalker: tuple | None = None,
    ) -> CreepForces:
        """Creep forces for creepages (xi, eta, phi) [-, -, 1/m].

        Args:
            creepages: tuple (xi, eta, phi); arrays broadcast together with the
                other inputs (elementwise evaluation).
            normal_load: N >= 0 [N]. a, b: semi-axes [m] (a along rolling).
            G: shear modulus [Pa]. nu: Poisson's ratio in [0, 0.5].
            mu: friction coefficient; overrides the law's own ``mu`` leaf
                (e.g. a per-contact friction map) when given.
            speed: rolling speed [m/s]; only the Polach 2005 friction law uses it.
            kalker: optional precomputed Kalker coefficients (C11, C22, C23, C33)
                for these contacts (e.g. tabulated along a contact table); skips
                `kalker_coefficients(a/b, nu)`, the dominant cost of the cheap laws.

        Raises:
            ValueError: with concrete inputs, naming the field (non-finite
                creepages, N < 0, a, b or G <= 0, nu outside [0, 0.5], mu <= 0).
        """
        if not isinstance(creepages, (tuple, list)) or len(creepages) != 3:
            raise TypeError("creepages must be a tuple (xi, eta, phi)")
        xi, eta, phi = creepages
        inputs = dict(xi=xi, eta=eta, phi=phi, normal_load=normal_load, a=a, b=b, G=G, nu=nu)
        if mu is not None:
            inputs["mu"] = mu
        if speed is not None:
            inputs["speed"] = speed
        # the computation dtype follows the call's inputs (Python scalars weakly typed), not
        # the law's leaves: float32 inputs give a float32 evaluation of a float64-built law
        dtype = jnp.result_type(float, *inputs.values())
        law = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)
        if mu is None:
            inputs["mu"] = law.mu
        vals = {k: jnp.asarray(v, dtype) for k, v in inputs.items()}
        if _is_concrete(tuple(vals.values())):
            _validate(type(self).__name__, vals)
        speed = vals.pop("speed", None)
        coeffs = None if kalker is None else tuple(jnp.asarray(c, dtype) for c in kalker)
        return _evaluate_blocked(self, law, vals, speed, coeffs)

    def _evaluate(self, law, vals, speed, coeffs) -> CreepForces:
        """Elementwise evaluation (``law``: self with leaves in the call dtype)."""
        vals = dict(vals)
        raw_load = vals.pop("normal_load")
        # lift-off (traced N < 0): softplus, kept > 0 where it underflows
        vals["N"] = softplus(raw_load, self.load_eps) + 1e-9 * self.load_eps
        if coeffs is None and self._needs_kalker:
            coeffs = kalker_coefficients(vals["a"] / vals["b"], vals["nu"], scheme=getattr(self, "scheme", "contact"))
        Fx, Fy, Mz = law._forces(speed=speed, coeffs=coeffs, **vals)
        if self._load_gate:  # a law that does not saturate with N: no load, no force
            loaded = raw_load > 0
            Fx, Fy, Mz = (jnp.where(loaded, F, jnp.zeros((), F.dtype)) for F in (Fx, Fy, Mz))
        xi, eta, phi = vals["xi"], vals["eta"], vals["phi"]
        wear = -(Fx * xi + Fy * eta)
        return CreepForces(Fx, Fy, Mz, wear, wear - Mz * phi)

    @abc.abstractmethod
    def _forces(self, *, xi, eta, phi, N, a, b, G, nu, mu, speed, coeffs):
        """(Fx, Fy, Mz) of the law; every concrete law implements it."""


BLOCK_SIZE = 4096
"""Contacts per block in the blocked evaluation of large batches (see `_evaluate_blocked`)."""


def _evaluate_blocked(self, law, vals, speed, coeffs) -> CreepForces:
    """Evaluate a law elementwise, in cache-sized blocks for large batches.

    The laws are elementwise but not one fused loop: XLA materialises every
    intermediate that feeds several consumers (tens per law), which for 1e6
    contacts means tens of full-size arrays through main memory.  For broadcast
    batches of at least 2 * BLOCK_SIZE contacts (and law leaves that are scalars)
    per-contact inputs are flattened and evaluated block by block in a
    ``lax.fori_loop`` (dynamic slices in, dynamic-update-slices out), so the
    intermediates stay in cache (2-3x faster on the 2-core CPU at 1e6 contacts).
    Scalar inputs (G, nu, ...) stay outside the blocks (a concrete nu keeps the
    pre-combined Kalker table).  Results are the same elementwise formulas;
    ``vmap``, ``jit`` and AD see ordinary JAX code.
    """
    per_contact = {k: v for k, v in vals.items() if v.ndim > 0}
    extra = {} if speed is None else {"speed": speed}
    extra.update({f"C{i}": c for i, c in enumerate(coeffs or ())})
    shapes = [v.shape for v in (*per_contact.values(), *extra.values())]
    shape = jnp.broadcast_shapes(*shapes) if shapes else ()
    size = int(np.prod(shape)) if shape else 1
    scalar_leaves = all(np.size(x) == 1 for x in jax.tree_util.tree_leaves(law))
    if not (self._blocked and size >= 2 * BLOCK_SIZE and scalar_leaves):
        return self._evaluate(law, vals, speed, coeffs)
    nblk = -(-size // BLOCK_SIZE)
    flat = {k: jnp.broadcast_to(v, shape).reshape(-1) for k, v in {**per_contact, **extra}.items()}
    scalars = {k: v for k, v in vals.items() if v.ndim == 0}

    def one(start):
        bl = {k: jax.lax.dynamic_slice_in_dim(v, start, BLOCK_SIZE) for k, v in flat.items()}
        v = {**scalars, **{k: bl[k] for k in per_contact}}
        cs = None if coeffs is None else tuple(bl[f"C{i}"] for i in range(len(coeffs)))
        return self._evaluate(law, v, bl.get("speed"), cs)

    # the last block is shifted back to end at the last contact (it overlaps the one
    # before and rewrites the same values): no padding, no copies of the inputs
    def body(i, outs):
        start = jnp.minimum(i * BLOCK_SIZE, size - BLOCK_SIZE)
        res = one(start)
        return jax.tree_util.tree_map(lambda o, r: jax.lax.dynamic_update_slice_in_dim(o, r, start, 0), outs, res)

    dtype = next(iter(flat.values())).dtype
    init = CreepForces(*(jnp.zeros((size,), dtype) for _ in CreepForces._fields))
    out = jax.lax.fori_loop(0, nblk, body, init)
    return jax.tree_util.tree_map(lambda x: x.reshape(shape), out)


def _validate(law, v):
    for k in ("xi", "eta", "phi", "normal_load", "a", "b", "G", "nu", "mu"):
        arr = np.asarray(v[k])
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{law}: {k} contains non-finite values")
    checks = (
        ("normal_load", lambda x: x >= 0, ">= 0 N"),
        ("a", lambda x: x > 0, "> 0 m"),
        ("b", lambda x: x > 0, "> 0 m"),
        ("G", lambda x: x > 0, "> 0 Pa"),
        ("nu", lambda x: (x >= 0) & (x <= 0.5), "in [0, 0.5]"),
        ("mu", lambda x: x > 0, "> 0"),
    )
    for k, ok, what in checks:
        arr = np.asarray(v[k])
        if not np.all(ok(arr)):
            raise ValueError(f"{law}: {k} must be {what}, got {arr}")
    if "speed" in v:
        arr = np.asarray(v["speed"])
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ValueError(f"{law}: speed must be finite and >= 0 m/s")


def _kalker_linear(xi, eta, phi, a, b, G, coeffs):
    c11, c22, c23, c33 = coeffs
    ab = a * b
    f11, f22 = G * ab * c11, G * ab * c22
    f23, f33 = G * ab * jnp.sqrt(ab) * c23, G * ab * ab * c33
    return (-f11 * xi, -f22 * eta - f23 * phi, f23 * eta - f33 * phi), (f11, f22, f23, f33)


# ----------------------------------------------------------------------------- Kalker linear
class KalkerLinear(CreepLaw):
    """Kalker's linear theory: Fx = -f11 xi, Fy = -f22 eta - f23 phi, Mz = f23 eta - f33 phi.

    No saturation (``mu`` is accepted for the common interface and ignored).

    Attributes:
        kalker_factor: scale on all f_ij (leaf; 1 = Kalker, <1 models reduced
            adhesion / contamination).
        mu: unused leaf kept for the common interface.
        scheme: nu interpolation of the Kalker table (static).
        load_eps: softplus width for traced negative loads [N] (static).
    """

    kalker_factor: Array = eqx.field(converter=_as_float, default=1.0)
    mu: Array = eqx.field(converter=_as_float, default=0.4)
    scheme: str = eqx.field(static=True, default="contact")
    load_eps: float = eqx.field(static=True, default=1e-3)

    _load_gate: ClassVar[bool] = True

    def __check_init__(self):
        _positive("kalker_factor", "KalkerLinear")(self.kalker_factor)
        _positive("mu", "KalkerLinear")(self.mu)
        _check_scheme(self.scheme, "KalkerLinear")

    def _forces(self, *, xi, eta, phi, N, a, b, G, nu, mu, speed, coeffs):
        (fx, fy, mz), _ = _kalker_linear(xi, eta, phi, a, b, G, coeffs)
        k = self.kalker_factor
        return k * fx, k * fy, k * mz


def _check_scheme(scheme, owner):
    if scheme not in NU_SCHEMES:
        raise ValueError(f"{owner}.scheme must be one of {NU_SCHEMES}, got {scheme!r}")


# ----------------------------------------------------------------------------- Shen-Hedrick-Elkins
class ShenHedrickElkins(CreepLaw):
    """Shen, Hedrick & Elkins (1983): Kalker linear (spin included) + cubic saturation.

    u = |F_lin|/(mu N) (|.| the smooth norm with width eps in creepage units,
    i.e. (f11 eps) in force), F = mu N (u - u^2/3 + u^3/27) for u < 3 and
    mu N beyond; Fx, Fy (and Mz if ``saturate_spin_moment``) are the linear
    values times F/|F_lin| (REFERENCES.md §4.1; OpenVSD leaves Mz
    unsaturated, which ``saturate_spin_moment=False`` reproduces).

    Attributes:
        mu: friction coefficient (leaf). kalker_factor: scale on f_ij (leaf).
        saturate_spin_moment, scheme, eps, load_eps: static options.
    """

    mu: Array = eqx.field(converter=_as_float, default=0.4)
    kalker_factor: Array = eqx.field(converter=_as_float, default=1.0)
    saturate_spin_moment: bool = eqx.field(static=True, default=True)
    scheme: str = eqx.field(static=True, default="contact")
    eps: float = eqx.field(static=True, default=1e-9)
    load_eps: float = eqx.field(static=True, default=1e-3)

    def __check_init__(self):
        _positive("mu", "ShenHedrickElkins")(self.mu)
        _positive("kalker_factor", "ShenHedrickElkins")(self.kalker_factor)
        _check_scheme(self.scheme, "ShenHedrickElkins")

    def _forces(self, *, xi, eta, phi, N, a, b, G, nu, mu, speed, coeffs):
        (fx, fy, mz), (f11, *_) = _kalker_linear(xi, eta, phi, a, b, G, coeffs)
        k = self.kalker_factor
        fx, fy, mz, f11 = k * fx, k * fy, k * mz, k * f11
        mun = mu * N
        u = jnp.sqrt(fx * fx + fy * fy + (f11 * self.eps) ** 2) / mun
        below = u < 3.0
        uc = jnp.where(below, u, 3.0)  # double where: each branch sees a safe argument
        ratio = jnp.where(below, 1.0 - uc / 3.0 + uc * uc / 27.0, 1.0 / jnp.where(below, 3.0, u))
        mz_out = ratio * mz if self.saturate_spin_moment else mz
        return ratio * fx, ratio * fy, mz_out


# ----------------------------------------------------------------------------- Polach
class Polach(CreepLaw):
    """Polach's method (1999, spin included) with the 2005 extension.

    REFERENCES.md §4.2 (Polach, VSD 33 Suppl. (1999) 728-739; Wear 258 (2005)
    992-1000)::

        |s_yc| = max(|eta + phi a|, |eta|)             (smooth max, width eps)
        s_c = sqrt(xi^2 + s_yc^2),  C_jj = sqrt((C11 xi)^2 + (C22 eta)^2)/|s|
        e = pi G a b C_jj s_c/(4 N mu)
        F = (2 N mu/pi) [kA e/(1 + (kA e)^2) + arctan(kS e)]
        k_s = 1 + 6.3 (1 - exp(-a/b)),  e_psi = 8 b sqrt(ab) G C23 |s_yc|/(3 k_s N mu)
        delta = (e_psi^2 - 1)/(e_psi^2 + 1)
        F_ys = (9/16) a mu N k_s [e_psi(-delta^3/3 + delta^2/2 - 1/6) + (1/3)(1 - delta^2)^{3/2}]
        Fx = -F xi/s_c,   Fy = -F eta/s_c - F_ys phi/s_c        (direction="creepage")
        mu = mu0 [(1 - A) exp(-B w) + A],   w = V s_c   (slip velocity)

    Force direction (static ``direction``): Polach's original law points the
    resultant along the creepage (xi, eta) with the direction-dependent slope
    C_jj, so for combined creepage it is not Kalker's linear law and it is
    not differentiable at zero creepage (the slope depends on the direction
    of approach).  The default ``"kalker"`` keeps Polach's magnitude F but
    points it along the Kalker-weighted creepage (C11 xi, C22 eta)::

        Fx = -F C11 xi |s|/(W s_c),  Fy = -F C22 eta |s|/(W s_c) - F_ys phi/s_c,
        W = sqrt((C11 xi)^2 + (C22 eta)^2)

    which is identical for pure longitudinal or lateral creepage, equals
    Kalker linear (Jacobian f11, f22, f23 at zero creepage) for small combined
    creepage, and turns the resultant by at most
    atan(C11/C22) - 45 deg (~3 deg at a = b) at saturation.
    ``"creepage"`` gives Polach's original (smoothed: slope C11 at exactly zero).

    Polach gives no spin moment; ``Mz`` here is Kalker's linear Mz times the
    reduction F/F_lin of the resultant (F_lin = G a b C_jj s_c).  With
    kA = kS = 1 and A = 1 it is the 1999 method and reduces to Kalker linear
    for pure longitudinal / lateral / spin creepage; kA, kS < 1 lower the
    initial slope by (kA + kS)/2.

    Attributes:
        mu: mu0, the friction coefficient at zero slip velocity (leaf).
        kA, kS: Polach 2005 reduction factors, 0 < k <= 1 (leaves).
        mu_ratio: A = mu_inf/mu0 > 0 (leaf; 1 = constant friction).
        decay: B [s/m] >= 0 (leaf; exponential friction decrease with w).
        direction, scheme, eps, load_eps: static options.
    """

    mu: Array = eqx.field(converter=_as_float, default=0.4)
    kA: Array = eqx.field(converter=_as_float, default=1.0)
    kS: Array = eqx.field(converter=_as_float, default=1.0)
    mu_ratio: Array = eqx.field(converter=_as_float, default=1.0)
    decay: Array = eqx.field(converter=_as_float, default=0.0)
    direction: str = eqx.field(static=True, default="kalker")
    scheme: str = eqx.field(static=True, default="contact")
    eps: float = eqx.field(static=True, default=1e-9)
    load_eps: float = eqx.field(static=True, default=1e-3)

    def __check_init__(self):
        for name in ("mu", "kA", "kS", "mu_ratio"):
            _positive(name, "Polach")(getattr(self, name))
        if _is_concrete(self.kA, self.kS, self.decay):
            if np.any(np.asarray(self.kA) > 1) or np.any(np.asarray(self.kS) > 1):
                raise ValueError("Polach.kA and Polach.kS must be <= 1")
            d = np.asarray(self.decay)
            if not np.all(np.isfinite(d)) or np.any(d < 0):
                raise ValueError("Polach.decay (B) must be finite and >= 0 s/m")
        if self.direction not in ("kalker", "creepage"):
            raise ValueError(f"Polach.direction must be 'kalker' or 'creepage', got {self.direction!r}")
        _check_scheme(self.scheme, "Polach")

    @classmethod
    def dry(cls, **kw) -> "Polach":
        """Polach (2005) 'dry' set: kA = 1, kS = 0.4, mu0 = 0.55, A = 0.4, B = 0.6 s/m.

        Literature default (REFERENCES.md §4.2: unverified, not a test oracle)."""
        return cls(**{**dict(mu=0.55, kA=1.0, kS=0.4, mu_ratio=0.4, decay=0.6), **kw})

    @classmethod
    def wet(cls, **kw) -> "Polach":
        """Polach (2005) 'wet' set: kA = 0.3, kS = 0.1, mu0 = 0.3, A = 0.4, B = 0.2 s/m (unverified)."""
        return cls(**{**dict(mu=0.30, kA=0.3, kS=0.1, mu_ratio=0.4, decay=0.2), **kw})

    def friction(self, slip_velocity: ArrayLike, mu: ArrayLike | None = None) -> Array:
        """mu(w) = mu0 [(1 - A) exp(-B w) + A] at slip velocity w [m/s]."""
        mu0 = self.mu if mu is None else jnp.asarray(mu)
        w = jnp.asarray(slip_velocity)
        return mu0 * ((1.0 - self.mu_ratio) * jnp.exp(-self.decay * w) + self.mu_ratio)

    def __call__(self, creepages, normal_load, a, b, G=STEEL_G, nu=STEEL_NU, mu=None, speed=None, kalker=None):
        if speed is None and _is_concrete(self.mu_ratio, self.decay):
            if np.any(np.asarray(self.mu_ratio) != 1.0) and np.any(np.asarray(self.decay) != 0.0):
                raise ValueError("Polach: slip-velocity-dependent friction (mu_ratio != 1, decay > 0) "
                                 "needs speed= (rolling speed, m/s)")
        return super().__call__(creepages, normal_load, a, b, G, nu, mu, speed, kalker)

    def _forces(self, *, xi, eta, phi, N, a, b, G, nu, mu, speed, coeffs):
        eps = self.eps
        c11, c22, c23, c33 = coeffs
        # spin-corrected lateral creepage magnitude (smooth max of the two)
        syc1 = jnp.sqrt((eta + phi * a) ** 2 + eps * eps)
        syc0 = jnp.sqrt(eta * eta + eps * eps)
        syc = smooth_max(syc1, syc0, eps)
        sc = jnp.sqrt(xi * xi + syc * syc)
        w = jnp.sqrt((c11 * xi) ** 2 + (c22 * eta) ** 2 + (c11 * eps) ** 2)  # |Kalker-weighted creepage|
        if speed is not None:
            mu = self.friction(speed * sc, mu)
        mun = mu * N
        ab = a * b
        gab = G * ab
        # e = pi G a b C_jj s_c/(4 N mu), C_jj = w/|s|
        e = (0.25 * jnp.pi) * gab * w * sc * jax.lax.rsqrt(xi * xi + eta * eta + eps * eps) / mun
        kAe = self.kA * e
        # F = (2 N mu/pi) e R with R = kA/(1 + (kA e)^2) + arctan(kS e)/e  (e > 0: no 0/0);
        # R/2 = F/F_lin, the reduction of the resultant below Kalker's linear value
        half_r = 0.5 * (self.kA / (1.0 + kAe * kAe) + jnp.arctan(self.kS * e) / e)
        ks = 1.0 + 6.3 * (1.0 - jnp.exp(-a / b))
        sab = jnp.sqrt(ab)
        epsi = 8.0 * b * sab * G * c23 * syc / (3.0 * ks * mun)
        e2 = epsi * epsi
        inv = 1.0 / (1.0 + e2)
        delta = (e2 - 1.0) * inv
        # (1 - delta^2)^{3/2} = 8 e^3/(1 + e^2)^3 exactly (e >= 0): no sqrt at 0
        root = 8.0 * epsi * e2 * (inv * inv * inv)
        fys = (9.0 / 16.0) * a * mun * ks * (epsi * (-delta**3 / 3.0 + delta**2 / 2.0 - 1.0 / 6.0) + root / 3.0)
        if self.direction == "kalker":
            # F along (C11 xi, C22 eta): Fx = -F C11 xi |s|/(W s_c) = -(R/2) G a b C11 xi,
            # exactly Kalker linear for small creepage
            Fx = -half_r * gab * c11 * xi
            Fy = -half_r * gab * c22 * eta - fys * phi / sc
        else:  # Polach's original: F along the creepage (xi, eta), F/s_c = (R/2) G a b w/|s|
            f_over_sc = half_r * gab * w * jax.lax.rsqrt(xi * xi + eta * eta + eps * eps)
            Fx = -f_over_sc * xi
            Fy = -f_over_sc * eta - fys * phi / sc
        Mz = half_r * (gab * sab * c23 * eta - gab * ab * c33 * phi)
        return Fx, Fy, Mz


# ----------------------------------------------------------------------------- Vermeulen-Johnson
def vermeulen_johnson_coefficients(a_over_b: ArrayLike, nu: ArrayLike):
    """Initial creep coefficients (C11^VJ, C22^VJ) of Vermeulen & Johnson (1964).

    Derived here from the Cerruti displacements of the Hertz-shaped traction
    q = q0 sqrt(1 - x^2/a^2 - y^2/b^2) (no-spin theory, stick ellipse touching
    the leading edge): with the Jahnke-Emde integrals B, C, D of
    k^2 = 1 - (short/long)^2,

    * a <= b:  C11 = pi/(B - nu (D - C)),          C22 = pi/(B - nu (a/b)^2 C)
    * a >  b:  C11 = pi (a/b)/((1 - nu) D + nu C),  C22 = pi (a/b)/(D - nu C)

    i.e. Johnson's Phi = pi/C11, Psi = pi/C22.  Circle: C11 = 16/(4 - 3 nu),
    C22 = 16/(4 - nu) (Johnson 1958), about 19 % and 6 % above Kalker's exact
    values at nu = 0.25.
    """
    g = jnp.asarray(a_over_b)
    nu = jnp.asarray(nu)
    short_over_long = jnp.where(g <= 1.0, g, 1.0 / g)
    ell = elliptic_integrals(1.0 - short_over_long**2)
    Bj, Cj, Dj = ell.B, ell.C, ell.D
    c11_lo = jnp.pi / (Bj - nu * (Dj - Cj))
    c22_lo = jnp.pi / (Bj - nu * g * g * Cj)
    c11_hi = jnp.pi * g / ((1.0 - nu) * Dj + nu * Cj)
    c22_hi = jnp.pi * g / (Dj - nu * Cj)
    return jnp.where(g <= 1.0, c11_lo, c11_hi), jnp.where(g <= 1.0, c22_lo, c22_hi)


class VermeulenJohnson(CreepLaw):
    """Vermeulen & Johnson (1964): cubic saturation of the resultant, no spin.

    tau = (G a b/(3 mu N)) sqrt((C11^VJ xi)^2 + (C22^VJ eta)^2)   (smooth norm, eps)
    F/(mu N) = 1 - (1 - tau)^3 for tau < 1, 1 beyond;
    Fx = -F (C11^VJ xi)/|.|, Fy = -F (C22^VJ eta)/|.|, Mz = 0 (phi ignored).

    The initial slopes C11^VJ, C22^VJ come from elliptic integrals
    (`vermeulen_johnson_coefficients`), not from Kalker's table; REFERENCES.md
    §4.1 lists the normalisation as unverified (a default, not a test oracle).

    Attributes:
        mu: friction coefficient (leaf). eps, load_eps: static.
    """

    _needs_kalker: ClassVar[bool] = False
    mu: Array = eqx.field(converter=_as_float, default=0.4)
    eps: float = eqx.field(static=True, default=1e-9)
    load_eps: float = eqx.field(static=True, default=1e-3)

    def __check_init__(self):
        _positive("mu", "VermeulenJohnson")(self.mu)

    def _forces(self, *, xi, eta, phi, N, a, b, G, nu, mu, speed, coeffs):
        c11, c22 = vermeulen_johnson_coefficients(a / b, nu)
        gab = G * a * b
        mun = mu * N
        tau = gab / (3.0 * mun) * jnp.sqrt((c11 * xi) ** 2 + (c22 * eta) ** 2 + (c11 * self.eps) ** 2)
        below = tau < 1.0
        tc = jnp.where(below, tau, 1.0)
        ratio = jnp.where(below, 1.0 - tc + tc * tc / 3.0, 1.0 / (3.0 * jnp.where(below, 1.0, tau)))
        return -ratio * gab * c11 * xi, -ratio * gab * c22 * eta, jnp.zeros_like(xi + eta + phi)


# ----------------------------------------------------------------------------- FASTSIM
class Fastsim(CreepLaw):
    """Kalker's FASTSIM on an nx x ny grid (`jaxrail.contact.fastsim`).

    Three flexibilities L1, L2, L3 from Kalker's coefficients, parabolic
    traction bound, smooth saturation (width ``smoothing``; 0 = Kalker's hard
    clip).  The tractions are divided by the grid's own traction-bound
    integral (2/pi) sum g dA, so full sliding gives exactly mu N on any grid;
    the linear (small-creepage) limit then equals Kalker linear for Fx, Fy to
    the grid's quadrature error (-0.15 % at 10 x 10, see docs/creep.md).  The
    spin moment follows the simplified theory (its Mz/eta and Mz/phi slopes
    are not Kalker's f23, f33: ~0.76 and ~0.84 of them at a/b = 1.5).
    Accepts broadcast arrays (internally a ``vmap`` over contacts).

    Attributes:
        mu: friction coefficient (leaf).
        nx, ny: x-steps per strip and number of strips (static).
        smoothing, scheme, load_eps: static options.
    """

    mu: Array = eqx.field(converter=_as_float, default=0.4)
    nx: int = eqx.field(static=True, default=20)
    ny: int = eqx.field(static=True, default=20)
    smoothing: float = eqx.field(static=True, default=1e-3)
    scheme: str = eqx.field(static=True, default="contact")
    load_eps: float = eqx.field(static=True, default=1e-3)

    def __check_init__(self):
        _positive("mu", "Fastsim")(self.mu)
        if not (isinstance(self.nx, int) and isinstance(self.ny, int) and self.nx >= 1 and self.ny >= 1):
            raise ValueError(f"Fastsim.nx and Fastsim.ny must be positive ints, got {self.nx}, {self.ny}")
        if not self.smoothing >= 0:
            raise ValueError("Fastsim.smoothing must be >= 0")
        _check_scheme(self.scheme, "Fastsim")

    def _forces(self, *, xi, eta, phi, N, a, b, G, nu, mu, speed, coeffs):
        c11, c22, c23, _ = coeffs
        L1 = 8.0 * a / (3.0 * c11 * G)
        L2 = 8.0 * a / (3.0 * c22 * G)
        L3 = jnp.pi * a * jnp.sqrt(a / b) / (4.0 * c23 * G)
        muz0 = mu * 2.0 * N / (jnp.pi * a * b)
        ux = a * xi / (muz0 * L1)
        uy = a * eta / (muz0 * L2)
        fx = a * b * phi / (muz0 * L3)
        fy = a * a * phi / (muz0 * L3)
        y, dy = uniform_strips(self.ny)
        t_max = _bound_integral(self.nx, y, dy)

        def one(ux_, uy_, fx_, fy_):
            return fastsim_normalized(ux_, uy_, fx_, fy_, nx=self.nx, y=y, dy=dy, smoothing=self.smoothing)

        shape = jnp.broadcast_shapes(*(jnp.shape(v) for v in (ux, uy, fx, fy, a, b, mu, N)))
        args = [jnp.broadcast_to(v, shape).reshape(-1) for v in (ux, uy, fx, fy)]
        T = jax.vmap(one)(*args)
        T = jax.tree_util.tree_map(lambda t: t.reshape(shape), T)
        mun = mu * N / t_max
        return mun * T.Tx, mun * T.Ty, mun * (a * T.mx_a - b * T.my_b)


def _bound_integral(nx, y, dy):
    """(2/pi) sum of the traction bound g over the grid cells (-> 1 as the grid is refined)."""
    x0 = np.sqrt(1.0 - y * y)
    dx = 2.0 * x0 / nx
    k = np.arange(nx)[:, None]
    x = x0 - (k + 0.5) * dx
    return float(2.0 / np.pi * np.sum((1.0 - x * x - y * y) * dx * dy))
