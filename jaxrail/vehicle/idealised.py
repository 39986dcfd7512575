"""Idealised linear configurations with analytic critical speeds (REFERENCES.md §5.2–5.3).

* `SingleWheelsetModel`: one wheelset (lateral y, yaw psi) tied by springs k_y, k_psi to
  a body moving at constant speed V; linear creep f11, f22; no spin creep, no
  gravitational stiffness (Wickens type)::

      m y'' + (2 f22/V) y' - 2 f22 psi + k_y y = 0
      I psi'' + (2 f11 l0^2/V) psi' + (2 f11 l0 lam/r0) y + k_psi psi = 0

* `RestrainedBogieModel`: a rigid two-axle bogie (wheelsets at +-a rigidly joined),
  restrained to the carbody by k_y, k_psi::

      m y'' + (4 f22/V) y' - 4 f22 psi + k_y y = 0
      I psi'' + 4 (f22 a^2 + f11 l0^2) psi'/V + (4 f11 l0 lam/r0) y + k_psi psi = 0

Both use the same state layout conventions as `jaxrail.VehicleModel` (positions, then
velocities) and the same ``rhs(t, x, args)`` / ``inputs(speed)`` interface, so every
stability function accepts them.  Their analytic critical speeds are
`analytic_critical_speed()` (None-free: NaN-free, +inf when stable at all speeds).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxrail._validate import concrete

from jaxrail.vehicle.inputs import RunInputs
from jaxrail.vehicle.layout import StateLayout

__all__ = ["SingleWheelsetModel", "RestrainedBogieModel", "single_wheelset", "restrained_bogie"]

_FIELDS = ("mass", "yaw_inertia", "ky", "kpsi", "f11", "f22", "r0", "l0", "conicity")


def _leaf(value: ArrayLike, name: str, owner: str, *, positive: bool = True, allow_zero: bool = False) -> Array:
    x = jnp.asarray(value, dtype=jnp.result_type(float))
    v = concrete(x)
    if v is None:  # traced under jit/vmap: the strict part becomes a status (traced_valid)
        from jaxrail._validate import note_traced
        note_traced(jnp.isfinite(x) & (x > 0) if positive and not allow_zero else jnp.isfinite(x))
        return x
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{owner}.{name} must be finite, got {v}")
    if positive and (np.any(v < 0) if allow_zero else np.any(v <= 0)):
        raise ValueError(f"{owner}.{name} must be {'>= 0' if allow_zero else '> 0'}, got {v}")
    return x


class _IdealisedModel(eqx.Module):
    mass: Float[Array, ""]
    yaw_inertia: Float[Array, ""]
    ky: Float[Array, ""]
    kpsi: Float[Array, ""]
    f11: Float[Array, ""]
    f22: Float[Array, ""]
    r0: Float[Array, ""]
    l0: Float[Array, ""]
    conicity: Float[Array, ""]

    body: str = eqx.field(static=True, default="wheelset0")

    def __check_init__(self):
        # the factories' checks, again for eqx.tree_at changes (concrete leaves only)
        owner = type(self).__name__
        for k in _FIELDS:
            _leaf(getattr(self, k), k, owner, allow_zero=k in ("ky", "kpsi"))

    @property
    def layout(self) -> StateLayout:
        return StateLayout.build([(self.body, "y"), (self.body, "psi")])

    @property
    def n_states(self) -> int:
        return 4

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.layout.names

    def inputs(self, speed: ArrayLike, track=None) -> RunInputs:
        """Running conditions at constant ``speed`` [m/s] (track ignored: ideal straight)."""
        return RunInputs(speed=speed, track=track)

    def equilibrium_state(self, args: RunInputs | None = None) -> Array:
        """The trivial equilibrium (all zeros)."""
        return jnp.zeros(4, dtype=jnp.result_type(self.mass))

    @abc.abstractmethod
    def _coefficients(self):
        """(creep multiplicity n, yaw creep-damping coefficient J) of the configuration."""

    def rhs(self, t: ArrayLike, x: Float[Array, " 4"], args: RunInputs) -> Float[Array, " 4"]:
        """dx/dt for x = [y, psi, y', psi'] (SI units; args from `inputs`)."""
        v = args.speed_at(t) if isinstance(args, RunInputs) else jnp.asarray(args)
        y, psi, yd, psid = x[0], x[1], x[2], x[3]
        n, jpsi = self._coefficients()
        ydd = (-(n * self.f22 / v) * yd + n * self.f22 * psi - self.ky * y) / self.mass
        psidd = (-(n * jpsi / v) * psid - (n * self.f11 * self.l0 * self.conicity / self.r0) * y
                 - self.kpsi * psi) / self.yaw_inertia
        return jnp.stack([yd, psid, ydd, psidd])


class SingleWheelsetModel(_IdealisedModel):
    """Single suspended wheelset, REFERENCES.md §5.2 (fields: SI; f11, f22 in N)."""

    def _coefficients(self):
        return 2.0, self.f11 * self.l0 ** 2

    def analytic_critical_speed(self) -> Array:
        """V_c [m/s] from the Hurwitz condition H3 = 0 (+inf when stable at all speeds)."""
        m, I, ky, kp = self.mass, self.yaw_inertia, self.ky, self.kpsi
        f11, f22, r0, l0, lam = self.f11, self.f22, self.r0, self.l0, self.conicity
        d = I * f22 + m * f11 * l0 ** 2
        num = 4 * l0 * r0 * d * (f11 * l0 ** 2 * ky + f22 * kp)
        den = 4 * lam * d ** 2 - l0 * r0 * (I * ky - m * kp) ** 2
        return jnp.where(den > 0, jnp.sqrt(num / jnp.where(den > 0, den, 1.0)), jnp.inf)


class RestrainedBogieModel(_IdealisedModel):
    """Rigid two-axle bogie restrained to the carbody, REFERENCES.md §5.3."""

    semi_wheelbase: Float[Array, ""] = None

    def __check_init__(self):
        if self.semi_wheelbase is None:
            raise ValueError("RestrainedBogieModel.semi_wheelbase is required")

    def _coefficients(self):
        return 4.0, self.f22 * self.semi_wheelbase ** 2 + self.f11 * self.l0 ** 2

    def analytic_critical_speed(self) -> Array:
        """V_c [m/s] of REFERENCES.md §5.3 (+inf when stable at all speeds)."""
        m, I, ky, kp = self.mass, self.yaw_inertia, self.ky, self.kpsi
        f11, f22, r0, l0, lam, a = self.f11, self.f22, self.r0, self.l0, self.conicity, self.semi_wheelbase
        J = f22 * a ** 2 + f11 * l0 ** 2
        D = I * f22 + m * J
        num = 16 * r0 * J * D * (J * ky + f22 * kp)
        den = 16 * lam * f11 * l0 * D ** 2 - r0 * J * (I * ky - m * kp) ** 2
        return jnp.where(den > 0, jnp.sqrt(num / jnp.where(den > 0, den, 1.0)), jnp.inf)


def single_wheelset(mass: ArrayLike = 1887.0, yaw_inertia: ArrayLike = 1067.0, ky: ArrayLike = 1.0e6,
                    kpsi: ArrayLike = 3.0e6, f11: ArrayLike = 9.0e6, f22: ArrayLike = 8.0e6,
                    r0: ArrayLike = 0.46, l0: ArrayLike = 0.7465, conicity: ArrayLike = 0.15) -> SingleWheelsetModel:
    """Single suspended wheelset of REFERENCES.md §5.2 (all arguments SI: kg, kg m^2, N/m,
    N m/rad, N, N, m, m, -).  Defaults are typical passenger-wheelset values."""
    vals = dict(mass=mass, yaw_inertia=yaw_inertia, ky=ky, kpsi=kpsi, f11=f11, f22=f22, r0=r0, l0=l0,
                conicity=conicity)
    leaves = {k: _leaf(v, k, "single_wheelset", allow_zero=k in ("ky", "kpsi")) for k, v in vals.items()}
    return SingleWheelsetModel(**leaves, body="wheelset0")


def restrained_bogie(mass: ArrayLike = 2400.0 + 2 * 1850.0, yaw_inertia: ArrayLike = 2400.0 + 2 * 1850.0 * 1.25 ** 2,
                     ky: ArrayLike = 2.0e6, kpsi: ArrayLike = 5.0e6, f11: ArrayLike = 9.0e6, f22: ArrayLike = 8.0e6,
                     r0: ArrayLike = 0.43, l0: ArrayLike = 0.7465, semi_wheelbase: ArrayLike = 1.25,
                     conicity: ArrayLike = 0.15) -> RestrainedBogieModel:
    """Rigid bogie restrained to the carbody, REFERENCES.md §5.3 (SI arguments).

    ``ky = kpsi = 0`` gives the free rigid bogie, unstable at every speed."""
    vals = dict(mass=mass, yaw_inertia=yaw_inertia, ky=ky, kpsi=kpsi, f11=f11, f22=f22, r0=r0, l0=l0,
                conicity=conicity)
    leaves = {k: _leaf(v, k, "restrained_bogie", allow_zero=k in ("ky", "kpsi")) for k, v in vals.items()}
    a = _leaf(semi_wheelbase, "semi_wheelbase", "restrained_bogie")
    return RestrainedBogieModel(**leaves, semi_wheelbase=a, body="frame0")
