"""Energy indices: [Loco-hunting]'s driving energy loss ratio (DELR) and the power
dissipated in dampers and wheel/rail contacts.

DELR ([Loco-hunting] eqs. 4-6)
------------------------
A "speed-state" run lets the vehicle coast (no traction) from the initial
speed v_0 through a rough section and on over smooth track; the kinetic
energy lost per unit mass and time is

    P = ΔE / (m t) = (v_t² − v_0²) / (2 t)   [W/kg],

evaluated with the predetermined initial speed v_0 and the final speed v_t
([Loco-hunting] §4.3).  As written in the paper, P is negative when the vehicle
loses speed; its magnitude grows as hunting stability falls ([Loco-hunting]
Fig. 14).  `delr` takes the speed series; `delr_from_speeds` the three numbers.

Dissipated power
----------------
`damper_power` = F · (dL/dt) for a damper force F (positive in tension, i.e.
opposing extension for a dissipative element F = c dL/dt) and its extension
rate; `contact_power` = −(Fx ξ + Fy η + Mz φ) V for the creep forces on the
wheel in Kalker's convention (as ``CreepForces.power`` of
`jaxrail.contact.creep`), both >= 0 for dissipative elements.
`mean_power` and `dissipated_energy` integrate such a power series over the
record (trapezoidal rule).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

__all__ = ["delr", "delr_from_speeds", "damper_power", "contact_power", "mean_power", "dissipated_energy"]


def delr_from_speeds(v0: ArrayLike, vt: ArrayLike, t: ArrayLike) -> Array:
    """P = (v_t² − v_0²) / (2 t) [W/kg] ([Loco-hunting] eq. 6); speeds [m/s], t [s]."""
    v0, vt = jnp.asarray(v0), jnp.asarray(vt)
    return (vt * vt - v0 * v0) / (2.0 * jnp.asarray(t))


def delr(speed: ArrayLike, dt: float, *, v0: ArrayLike | None = None, final_window: float = 0.0) -> Array:
    """DELR of a coasting run from its forward-speed series.

    Args:
        speed: forward speed [m/s], 1-D, sampled every ``dt`` [s].
        v0: the predetermined initial speed [m/s]; default ``speed[0]``.
        final_window: average the final speed over this last stretch [s]
            (0 = the last sample) to smooth the irregularity-induced ripple.

    Returns:
        P [W/kg] over the whole record, t = (n − 1) dt.
    """
    v = jnp.asarray(speed)
    if v.ndim != 1 or v.shape[0] < 2:
        raise ValueError(f"speed must be 1-D with >= 2 samples, got shape {v.shape}")
    n = v.shape[0]
    m = max(1, min(n, int(round(float(final_window) / float(dt))) + 1)) if final_window > 0 else 1
    vt = jnp.mean(v[n - m:])
    v_start = v[0] if v0 is None else jnp.asarray(v0, dtype=v.dtype)
    return delr_from_speeds(v_start, vt, (n - 1) * float(dt))


def damper_power(force: ArrayLike, extension_rate: ArrayLike) -> Array:
    """Power dissipated in a damper, F · dL/dt [W] (F positive in tension)."""
    return jnp.asarray(force) * jnp.asarray(extension_rate)


def contact_power(Fx: ArrayLike, Fy: ArrayLike, Mz: ArrayLike, xi: ArrayLike, eta: ArrayLike, phi: ArrayLike,
                  speed: ArrayLike) -> Array:
    """Frictional power of a contact, −(Fx ξ + Fy η + Mz φ) V [W] (forces on the wheel, Kalker's signs)."""
    return -(jnp.asarray(Fx) * xi + jnp.asarray(Fy) * eta + jnp.asarray(Mz) * phi) * jnp.asarray(speed)


def dissipated_energy(power: ArrayLike, dt: float) -> Array:
    """∫ P dt over the last axis (trapezoidal rule) [J]."""
    p = jnp.asarray(power)
    return (jnp.sum(p, axis=-1) - 0.5 * (p[..., 0] + p[..., -1])) * float(dt)


def mean_power(power: ArrayLike, dt: float) -> Array:
    """Time-mean of a power series over the record, ∫ P dt / (t_f − t_0) [W]."""
    p = jnp.asarray(power)
    return dissipated_energy(p, dt) / ((p.shape[-1] - 1) * float(dt))
