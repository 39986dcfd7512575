"""`tabulate_patch`: the Hertz ellipse and Kalker's coefficients of a profile-derived table,
computed once at the table's nodes (a `ContactPatch`), so that the vehicle model's rhs no
longer evaluates them.

At fixed curvatures the Hertz semi-axes grow as N^(1/3) and their ratio a/b (hence Kalker's
C_ij) does not depend on N, so a = a0 (N/N0)^(1/3), b = b0 (N/N0)^(1/3) with a0, b0 at any
reference load N0 is the Hertz ellipse itself: at the nodes the tabulated path equals the
curvature path exactly (up to the "fast"/"exact" Hertz method).  Between the nodes the two
differ by interpolation: the curvature path interpolates the curvatures and then applies
Hertz, the tabulated one interpolates a0, b0 and C_ij (tests/test_dytsi.py measures it on
S1002/UIC60, including the contact-point jumps and the conformal flange root).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import ArrayLike

from jaxrail.contact.hertz import hertz_ellipse
from jaxrail.contact.kalker import kalker_coefficients
from jaxrail.contact.table import PATCH_FIELDS, ContactPatch, ContactTable

__all__ = ["tabulate_patch"]


def tabulate_patch(table: ContactTable, *, normal_load: ArrayLike = 1.0e5, young: ArrayLike = 2.1e11,
                   poisson: ArrayLike = 0.28, hertz_method: str = "exact", scheme: str = "contact") -> ContactTable:
    """``table`` with a `ContactPatch` from its own curvatures and rolling radii (Hertz, Kalker).

    Args:
        table: a `ContactTable` with curvatures (e.g. from `jaxrail.contact.geometry`).
        normal_load: reference load N0 [N] of the tabulated semi-axes (any positive value:
            the model rescales by (N/N0)^(1/3)); also the load of the tabulated penetration.
        young, poisson: E [Pa] and nu of both bodies; use the vehicle's
            `ContactSettings.young`/``poisson`` (the model's creep law takes G from the
            vehicle, the C_ij are tabulated at this nu).
        hertz_method: ``"exact"`` (default) or ``"fast"`` (`hertz_ellipse`).
        scheme: nu interpolation of Kalker's table (`kalker_coefficients`).

    Returns:
        A copy of ``table`` with ``patch`` set (C33 included).  ``ValueError`` (from
        `hertz_ellipse`) where a node's curvature sum is not positive.
    """
    n0 = jnp.broadcast_to(jnp.asarray(normal_load, table.y.dtype), table.y.shape)
    fields = {}
    for side in ("left", "right"):
        hz = hertz_ellipse(n0, wheel_radius=getattr(table, f"r_{side}"),
                           wheel_curvature=getattr(table, f"curvature_wheel_{side}"),
                           rail_curvature=getattr(table, f"curvature_rail_{side}"), E=young, nu=poisson,
                           method=hertz_method)
        c = kalker_coefficients(hz.a / hz.b, poisson, scheme=scheme)
        fields.update({f"a_{side}": hz.a, f"b_{side}": hz.b, f"normal_load_{side}": n0,
                       f"penetration_{side}": hz.approach})
        fields.update({f"c{ij}_{side}": cij for ij, cij in zip(("11", "22", "23", "33"), c)})
    steps = (table.jump_left | table.jump_right)[..., :-1]
    patch = ContactPatch.build(table.y, steps, **{k: fields[k] for k in PATCH_FIELDS})
    return ContactTable(**{f: getattr(table, f) for f in table.__dataclass_fields__ if f != "patch"}, patch=patch)
