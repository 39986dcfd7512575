"""Exact linearisation x' ≈ A (x − x*) of any jaxrail model (``jax.jacfwd`` of the rhs),
the lateral-only sub-system, and equivalent linearisations of clearances ([Loco-hunting] eq. 7).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxrail.stability._common import _gate, check_model, check_speed
from jaxrail.stability.equilibrium import equilibrium

__all__ = ["linearize", "lateral_indices", "state_indices", "equivalent_clearance_stiffness", "LATERAL_DOFS"]

LATERAL_DOFS = ("y", "phi", "psi")
_VERTICAL_HINTS = ("vert", "bounce", "pitch", "theta", ".z", "_z")


def _resolve_x_eq(model, args, x_eq):
    if x_eq is None:
        return jnp.asarray(model.equilibrium_state(args))
    if isinstance(x_eq, str):
        if x_eq != "solve":
            raise ValueError(f"x_eq must be None, 'solve' or a state vector, got {x_eq!r}")
        return equilibrium(model, args=args).x
    x_eq = jnp.asarray(x_eq)
    if x_eq.shape != (model.layout.n_states,):
        raise ValueError(f"x_eq must have shape ({model.layout.n_states},), got {x_eq.shape}")
    return x_eq


def linearize(model, speed=None, x_eq=None, *, args=None, states=None) -> Float[Array, "m m"]:
    """State matrix A = ∂rhs/∂x at the equilibrium, exact (forward-mode autodiff).

    Args:
        model: any jaxrail model (``rhs(t, x, args)``, ``inputs``, ``layout``).
        speed: forward speed V [m/s] (> 0); ignored when ``args`` is given.
        x_eq: the linearisation point: ``None`` → ``model.equilibrium_state(args)`` (the
            trivial zero state on ideal straight track), ``"solve"`` → `equilibrium`
            (Newton), or an explicit state vector.
        args: running conditions (``model.inputs(speed, track)``).
        states: which states form the system: ``None`` (all), ``"lateral"`` (see
            `lateral_indices`) or a sequence of state names / indices.  The other states
            are held at ``x_eq`` (exact when the chosen block is decoupled from the rest).

    Returns:
        A with shape (m, m), m = number of chosen states, in the layout's order; units
        [d(x_i)/dt / x_j].  jit-, vmap- and differentiation-safe.  Under jit/vmap a traced
        parameter that fails its construction check, or a speed that is not finite and
        > 0, gives an all-NaN A (`modes` and `min_damping_ratio` are then NaN too).
    """
    check_model(model)
    if args is None:
        if speed is None:
            raise ValueError("linearize: give speed [m/s] or args")
        check_speed(speed)
        if isinstance(speed, (int, float, np.ndarray, np.generic)):
            speed = jnp.asarray(speed, dtype=jnp.result_type(float))   # traced, not static: no recompiles
        args = model.inputs(speed)
    idx = state_indices(model, states)
    # a traced invalid parameter or speed: NaN, never a plausible state matrix
    return _gate(model, args, _linearize(model, args, x_eq, tuple(int(i) for i in idx)))


@eqx.filter_jit
def _linearize(model, args, x_eq, idx):
    idx = np.asarray(idx, dtype=int)
    x0 = _resolve_x_eq(model, args, x_eq)
    t0 = jnp.zeros((), x0.dtype)
    if idx.size == x0.shape[0]:
        A = jax.jacfwd(lambda x: model.rhs(t0, x, args))(x0)
    else:
        jidx = jnp.asarray(idx)

        def sub(xs):
            return model.rhs(t0, x0.at[jidx].set(xs), args)[jidx]

        A = jax.jacfwd(sub)(x0[jidx])
    return A


def state_indices(model, states) -> np.ndarray:
    """Static indices of the states to keep: ``None`` → all, ``"lateral"`` → `lateral_indices`,
    a sequence of names or ints → those."""
    n = model.layout.n_states
    if states is None or (isinstance(states, str) and states == "all"):
        return np.arange(n)
    if isinstance(states, str):
        if states == "lateral":
            return lateral_indices(model)
        raise ValueError(f"states must be None, 'all', 'lateral' or a sequence of names/indices, got {states!r}")
    out = []
    for s in states:
        out.append(model.layout.index(s) if isinstance(s, str) else int(s))
    idx = np.asarray(out, dtype=int)
    if idx.size == 0 or np.any(idx < 0) or np.any(idx >= n) or len(set(idx.tolist())) != idx.size:
        raise ValueError(f"states: indices must be distinct and in [0, {n}), got {idx}")
    return idx


def lateral_indices(model, speed: float = 50.0) -> np.ndarray:
    """Static indices of the lateral sub-system: the (y, phi, psi) coordinates, their
    velocities and every state coupled to them.

    With concrete parameters the coupling is read from the exact Jacobian at ``speed``
    (the connected component of the lateral coordinates in the graph of the non-zero
    entries of A, so a vertical state coupled through an asymmetry is kept).  Under
    jit/vmap (traced parameters) a name rule is used instead: lateral coordinates and
    velocities plus every internal state whose name has none of
    ``vert, bounce, pitch, theta, .z, _z``.  Compute the indices outside the transform and
    pass them as ``states=`` to be exact.
    """
    lay = model.layout
    lateral = [i for i, (d, k) in enumerate(zip(lay.dofs, lay.kinds)) if k != "internal" and d in LATERAL_DOFS]
    try:
        A = np.asarray(jax.device_get(linearize(model, speed)))
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError, TypeError):
        A = None
    if A is None or not np.all(np.isfinite(A)):
        keep = list(lateral)
        for i, (name, k) in enumerate(zip(lay.names, lay.kinds)):
            if k == "internal" and not any(h in name.lower() for h in _VERTICAL_HINTS):
                keep.append(i)
        return np.asarray(sorted(keep), dtype=int)
    adj = (A != 0) | (A.T != 0)
    keep = np.zeros(lay.n_states, bool)
    keep[lateral] = True
    frontier = list(lateral)
    while frontier:
        i = frontier.pop()
        for j in np.nonzero(adj[i] & ~keep)[0]:
            keep[j] = True
            frontier.append(j)
    return np.nonzero(keep)[0]


def equivalent_clearance_stiffness(stiffness: ArrayLike, amplitude: ArrayLike,
                                   clearance: ArrayLike = 0.5e-3) -> Array:
    """Equivalent (secant) stiffness of a spring behind a lateral clearance, [Loco-hunting] eq. 7.

        Keq = 0                      for Y <= c
        Keq = K (Y − c) / Y          for Y >  c

    Args:
        stiffness: K [N/m] ([Loco-hunting]: axlebox lateral stiffness 5.1 kN/mm = 5.1e6 N/m).
        amplitude: relative wheelset-to-frame displacement amplitude Y_w2b [m] (> 0).
        clearance: c [m] ([Loco-hunting]: 0.5 mm).

    Returns:
        Keq [N/m]; differentiable in K, Y and c (the kink at Y = c is kept, as in the paper).
    """
    K, Y, c = (jnp.asarray(a, dtype=jnp.result_type(float)) for a in (stiffness, amplitude, clearance))
    try:
        if np.any(np.asarray(Y) <= 0):
            raise ValueError(f"equivalent_clearance_stiffness: amplitude must be > 0 m, got {np.asarray(Y)}")
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        pass
    Ysafe = jnp.where(Y > 0, Y, 1.0)
    return jnp.where(Y > c, K * (Y - c) / Ysafe, jnp.zeros_like(K * Y))
