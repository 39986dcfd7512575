"""Root loci along a path in speed, conicity or any parameter leaf, with mode tracking,
and [EMU-wear]'s threatening hunting mode (THMM) and velocity jump (VJ).
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float, Int

from jaxrail import _linalg as la
from jaxrail.stability._common import check_model, check_speed, coordinate_inertia
from jaxrail.stability.linearize import linearize, state_indices
from jaxrail.stability.modes import HUNTING_KINDS, KINDS, _analyse, _meta, kind_codes

__all__ = ["RootLocus", "root_locus", "track_modes", "thmm", "velocity_jump", "with_conicity"]

#: weight of the eigenvalue distance against eigenvector similarity in `track_modes`
EIGENVALUE_WEIGHT = 0.5


class RootLocus(eqx.Module):
    """Eigenvalues along a path; column j of every (k, m) field is one tracked locus.

    Attributes:
        parameter: the path values, shape (k,) (speeds [m/s] for a speed path).
        speed: forward speed at each point [m/s], shape (k,).
        eigenvalues: λ [1/s], shape (k, m).
        damping_ratio: ζ = −Re λ/|λ|, shape (k, m).
        frequency: |Im λ|/2π [Hz], shape (k, m).
        kind_code: index into `KINDS` at each point, shape (k, m).
        upper: Im λ ≥ 0 (one member of each conjugate pair), shape (k, m).
        energy: kinetic-energy shares per coordinate, shape (k, m, c).
        eigenvectors: unit right eigenvectors, shape (k, m_states, m).
        mac: |φ(k)ᴴ φ(k+1)| of each locus between neighbouring points, shape (k−1, m);
            values near 1 mean a continuous locus (mode tracking diagnostic).
        parameter_name: what ``parameter`` is ("speed", "conicity", ...).
    """

    parameter: Float[Array, " k"]
    speed: Float[Array, " k"]
    eigenvalues: Complex[Array, "k m"]
    damping_ratio: Float[Array, "k m"]
    frequency: Float[Array, "k m"]
    kind_code: Int[Array, "k m"]
    upper: Bool[Array, "k m"]
    energy: Float[Array, "k m c"]
    eigenvectors: Complex[Array, "k s m"]
    mac: Float[Array, "k1 m"]
    parameter_name: str = eqx.field(static=True, default="speed")
    states: tuple = eqx.field(static=True, default=())
    coordinates: tuple = eqx.field(static=True, default=())

    @property
    def kind(self) -> np.ndarray:
        return np.asarray(KINDS, dtype=object)[np.asarray(self.kind_code)]

    def locus_kind(self) -> np.ndarray:
        """The most frequent label of each locus along the path, shape (m,)."""
        codes = np.asarray(self.kind_code)
        out = [np.bincount(codes[:, j], minlength=len(KINDS)).argmax() for j in range(codes.shape[1])]
        return np.asarray(KINDS, dtype=object)[np.asarray(out)]


def with_conicity(model, conicity):
    """The model with a linear contact of equivalent conicity ``conicity`` (differentiable).

    Idealised models: replaces the ``conicity`` leaf.  Models holding ``contact`` (a
    `ContactTable` or a tuple of them): replaces each table by
    ``ContactTable.from_conicity(conicity, r0=<table r0>)`` on the same y-grid size.
    """
    if hasattr(model, "contact"):
        from jaxrail.contact import ContactTable

        def new(t):
            try:
                y_max = float(np.max(np.abs(np.asarray(t.y))))
            except Exception:
                y_max = 0.020
            # a fixed (static) name, so that tables of different conicities share compiled code
            return ContactTable.from_conicity(conicity, r0=t.r0_left, n=int(t.y.shape[-1]), y_max=y_max,
                                              name="linear conicity")

        tables = model.contact
        repl = tuple(new(t) for t in tables) if isinstance(tables, (tuple, list)) else new(tables)
        return eqx.tree_at(lambda m: m.contact, model, repl)
    if hasattr(model, "conicity"):
        return eqx.tree_at(lambda m: m.conicity, model, jnp.asarray(conicity, jnp.result_type(float)))
    raise TypeError(f"with_conicity: {type(model).__name__} has neither `contact` nor `conicity`")


def _greedy_match(S):
    """perm with perm[i] = column matched to row i, greedy on the largest scores."""
    m = S.shape[0]

    def body(_, carry):
        S, perm = carry
        flat = jnp.argmax(S)
        i, j = flat // m, flat % m
        perm = perm.at[i].set(j.astype(jnp.int32))
        S = S.at[i, :].set(-jnp.inf).at[:, j].set(-jnp.inf)
        return S, perm

    _, perm = jax.lax.fori_loop(0, m, body, (S, jnp.zeros(m, jnp.int32)))
    return perm


def track_modes(eigenvalues, eigenvectors):
    """Reorder the modes at each path point so each column is a continuous locus.

    Neighbouring points are matched greedily on the score
    |φᵢᴴψⱼ| − 0.5 |λᵢ − μⱼ| / (|λᵢ| + |μⱼ|) − [sign Im λᵢ ≠ sign Im μⱼ]
    (unit eigenvectors φ, ψ), each point against the already-tracked previous one.

    Args:
        eigenvalues: (k, m); eigenvectors: (k, s, m) unit columns.

    Returns:
        (perm (k, m) int, mac (k−1, m)): ``eigenvalues[p, perm[p]]`` is tracked.
    """
    lam, V = jnp.asarray(eigenvalues), jnp.asarray(eigenvectors)

    def step(carry, cur):
        lp, Vp = carry
        lc, Vc = cur
        mac = jnp.abs(jnp.conj(Vp).T @ Vc)
        dist = jnp.abs(lp[:, None] - lc[None, :]) / (jnp.abs(lp)[:, None] + jnp.abs(lc)[None, :] + 1e-30)
        flip = (jnp.sign(jnp.imag(lp))[:, None] * jnp.sign(jnp.imag(lc))[None, :]) < 0
        perm = _greedy_match(mac - EIGENVALUE_WEIGHT * dist - 1.0 * flip)
        lt, Vt = lc[perm], Vc[:, perm]
        return (lt, Vt), (perm, mac[jnp.arange(lc.shape[0]), perm])

    (_, _), (perms, macs) = jax.lax.scan(step, (lam[0], V[0]), (lam[1:], V[1:]))
    perm0 = jnp.arange(lam.shape[1], dtype=jnp.int32)[None]
    return jnp.concatenate([perm0, perms], 0), macs


def root_locus(model, path, *, update: Callable | str | None = None, where: Callable | None = None,
               speed=None, states=None, x_eq=None, track: bool = True) -> RootLocus:
    """Tracked root locus along a path.

    Args:
        model: any jaxrail model.
        path: 1-D array of path values: speeds [m/s] (default), or parameter values when
            ``update``/``where`` is given.
        update: ``update(model, value) -> model`` for a parameter path, or ``"conicity"``
            (`with_conicity`, [EMU-wear]/001 conicity loci).
        where: alternative to ``update``: ``where(model)`` picks the leaf set to each value
            (``eqx.tree_at``), e.g. ``lambda m: m.kpsi``.
        speed: forward speed [m/s] for a parameter path (scalar or shape (k,)).
        states, x_eq: as `linearize`.
        track: match modes between neighbouring points (`track_modes`); otherwise each
            point is ordered by damping ratio.

    Returns:
        `RootLocus` (one batched eigen-decomposition over the path, then tracking).
    """
    check_model(model)
    path = jnp.asarray(path, dtype=jnp.result_type(float))
    if path.ndim != 1 or path.shape[0] < 1:
        raise ValueError(f"path must be a 1-D array of values, got shape {path.shape}")
    idx = state_indices(model, states)
    name = "speed"
    if update is None and where is None:
        check_speed(path, "path (speeds)")
        speeds = path
    else:
        if speed is None:
            raise ValueError("root_locus: a parameter path needs speed= [m/s]")
        check_speed(speed)
        speeds = jnp.broadcast_to(jnp.asarray(speed, path.dtype), path.shape)
        if isinstance(update, str):
            if update != "conicity":
                raise ValueError(f"update must be a callable or 'conicity', got {update!r}")
            update, name = with_conicity, "conicity"
        else:
            name = "parameter"
    return _root_locus(model, path, speeds, x_eq, update=update, where=where, idx=tuple(int(i) for i in idx),
                       track=bool(track), name=name)


@eqx.filter_jit
def _root_locus(model, path, speeds, x_eq, *, update, where, idx, track, name):
    idx = np.asarray(idx, dtype=int)
    meta = _meta(model, idx)
    inertia = coordinate_inertia(model)
    names = tuple(model.layout.names[i] for i in idx)

    def make(p):
        if update is not None:
            return update(model, p)
        if where is not None:
            return eqx.tree_at(where, model, p)
        return model

    def point(p, v):
        mdl = make(p)
        A = linearize(mdl, v, x_eq, states=idx)
        lam, V = la.eig(A)
        return _analyse(A, lam, V, v, meta, inertia, names)

    ms = jax.vmap(point)(path, speeds)
    if track and path.shape[0] > 1:
        perm, mac = track_modes(ms.eigenvalues, ms.eigenvectors)
    else:
        perm = jnp.broadcast_to(jnp.arange(ms.eigenvalues.shape[-1]), ms.eigenvalues.shape)
        mac = jnp.ones((max(path.shape[0] - 1, 0), ms.eigenvalues.shape[-1]))

    def take(x):
        return jnp.take_along_axis(x, perm, axis=1)

    return RootLocus(parameter=path, speed=speeds, eigenvalues=take(ms.eigenvalues),
                     damping_ratio=take(ms.damping_ratio), frequency=take(ms.frequency),
                     kind_code=take(ms.kind_code), upper=take(ms.upper),
                     energy=jnp.take_along_axis(ms.energy, perm[:, :, None], axis=1),
                     eigenvectors=jnp.take_along_axis(ms.eigenvectors, perm[:, None, :], axis=2),
                     mac=mac, parameter_name=name, states=names, coordinates=meta.coord_names)


def thmm(locus, kinds=HUNTING_KINDS):
    """[EMU-wear]'s threatening hunting mode at each path point: the least-damped upper mode
    among ``kinds``.

    Returns:
        dict with numpy arrays ``index`` (column of the locus, −1 if none), ``damping_ratio``,
        ``frequency`` [Hz] and ``kind`` (labels; "none" where no hunting mode exists).
    """
    codes = np.asarray(kind_codes(kinds))
    kc = np.asarray(locus.kind_code)
    ok = np.isin(kc, codes) & np.asarray(locus.upper) & (np.asarray(locus.frequency) > 0)
    z = np.where(ok, np.asarray(locus.damping_ratio), np.inf)
    j = np.argmin(z, axis=-1)
    have = ok.any(axis=-1)
    rows = np.arange(z.shape[0])
    kind = np.where(have, np.asarray(KINDS, dtype=object)[kc[rows, j]], "none")
    return {"index": np.where(have, j, -1), "damping_ratio": np.where(have, z[rows, j], np.nan),
            "frequency": np.where(have, np.asarray(locus.frequency)[rows, j], np.nan), "kind": kind}


def velocity_jump(locus, *, from_kind: str = "carbody_hunting", to_kind: str = "bogie_hunting") -> float:
    """[EMU-wear]'s velocity jump VJ [m/s]: the first speed of a speed locus at which the THMM
    changes from ``from_kind`` (primary hunting) to ``to_kind`` (secondary hunting);
    +inf when it does not happen in the sweep ([EMU-wear] Table 5 prints ">900 km/h")."""
    t = thmm(locus)
    v = np.asarray(locus.speed)
    k = t["kind"]
    for i in range(1, len(k)):
        if k[i - 1] == from_kind and k[i] == to_kind:
            return float(v[i])
    return float("inf")
