"""Multi-objective particle swarm optimisation with an adaptive-grid archive (MOPSO; Coello
Coello, Toscano Pulido & Salazar Lechuga 2004, IEEE TEC 8(3) 256–279) on the unit cube,
the swarm evaluated as one batch.

    res = mopso(lambda u: objectives(u), dimension=6, key=jax.random.key(0),
                population=100, iterations=100)
    res.pareto_x, res.pareto_objectives            # the archive (NumPy)

[EMU-wear] (suspension parameters of a high-speed car against ride comfort at low conicity,
stability at high conicity and a hollow-wear index) and [Loco-hunting] (tread-profile points against a
target equivalent-conicity function) use this adaptive-grid MOPSO ("AGA-MOPSO").  As in
`nsga2`, ``objective`` receives the whole swarm u (N, d) per iteration, every objective is
**minimised**, and a particle whose objectives are not all finite, or whose status failed
(``objective`` may return ``(objectives, status)``, see `nsga2`), is *infeasible*: it never
enters the archive, never replaces a feasible personal best and never stops the run.

One iteration, for every particle i (r₁, r₂ uniform in [0, 1] per variable)::

    v_i ← w v_i + c₁ r₁ (p_i − x_i) + c₂ r₂ (a_h − x_i),     x_i ← x_i + v_i

where p_i is the particle's personal best and a_h a leader drawn from the archive: the
archive's objective space is divided into ``grid`` divisions per objective (bounds from the
archive itself, recomputed every iteration — the adaptive grid); a hypercube holding n
members has fitness 10/n, a cube is drawn by roulette on that fitness and a member
uniformly within it, i.e. member weights ∝ 1/n².  A variable that leaves [0, 1] is put on
the bound and its velocity reversed.  Mutation (Coello's turbulence operator): with
probability s = max(0, 1 − g/(G·``mutation``))^1.5 at iteration g of G a particle has one
variable redrawn uniformly in [x − s, x + s] ∩ [0, 1], so it acts on the whole swarm and
range at the start and on none after the first ``mutation`` fraction of the run.
The personal best is replaced when the new position dominates it, kept when it dominates
the new position, and otherwise replaced with probability 1/2.  The archive (capacity
``archive``) receives every feasible non-dominated position not dominated by a member;
dominated members leave; objective-space duplicates are kept once; an overfull archive
loses members from its most crowded hypercubes first and, among equally crowded cubes,
those of smallest crowding distance (Deb et al. 2002; computed once per update): with three
or more objectives most cubes hold a single member, and removing at random there let the
archive contract away from the extremes (measured on DTLZ2, see docs/design.md).
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxrail.design.nsga2 import (_UNRANKED, ParetoResult, _evaluate, _initial_population, _pairwise_dominates,
                                  crowding_distance, dominates)

__all__ = ["mopso", "grid_cells"]


def grid_cells(F: Float[Array, "N M"], valid: Bool[Array, " N"], divisions: int) -> tuple[Int[Array, " N"], Int[Array, " N"]]:
    """Adaptive-grid hypercube of every member and the occupancy of its cube.

    The bounds in each objective are the valid members' min and max; a member's cell index
    in objective m is ⌊divisions·(f_m − lo_m)/(hi_m − lo_m)⌋ clipped to [0, divisions − 1]
    (0 where hi = lo); the cube is the mixed-radix number of those indices.  Returns
    ``(cube, count)`` where count is the number of valid members in the same cube (0 for
    invalid members, whose cube is −1)."""
    N, M = F.shape
    Fz = jnp.where(valid[:, None], F, 0.0)
    lo = jnp.min(jnp.where(valid[:, None], Fz, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(valid[:, None], Fz, -jnp.inf), axis=0)
    span = hi - lo
    ok = jnp.isfinite(span) & (span > 0)
    cell = jnp.where(ok, jnp.floor(divisions * (Fz - lo) / jnp.where(ok, span, 1.0)), 0.0)
    cell = jnp.clip(cell, 0, divisions - 1).astype(jnp.int32)
    radix = jnp.asarray(np.asarray([divisions ** m for m in range(M)]), jnp.int32)
    cube = jnp.where(valid, jnp.sum(cell * radix, axis=1, dtype=jnp.int32), -1)
    sorted_cube = jnp.sort(cube)
    count = (jnp.searchsorted(sorted_cube, cube, side="right") - jnp.searchsorted(sorted_cube, cube, side="left"))
    return cube, jnp.where(valid, count, 0).astype(jnp.int32)


@eqx.filter_jit
def _update_archive(key, AX, AF, Amask, X, F, feasible, divisions):
    """Archive ∪ new feasible positions → their non-dominated, de-duplicated members, cut to
    the capacity from the most crowded hypercubes (random member of the fullest cube)."""
    R = AX.shape[0]
    CX, CF = jnp.concatenate([AX, X]), jnp.concatenate([AF, jnp.where(feasible[:, None], F, 0.0)])
    valid = jnp.concatenate([Amask, feasible])
    n = CX.shape[0]
    dom = _pairwise_dominates(CF, CF) & valid[:, None]
    keep = valid & ~jnp.any(dom, axis=0)
    same = jnp.all(CF[:, None, :] == CF[None, :, :], axis=-1) & keep[:, None] & keep[None, :]
    earlier = jnp.tril(jnp.ones((n, n), bool), -1)             # earlier[i, j] = j < i
    keep = keep & ~jnp.any(same & earlier, axis=1)
    cube, count = grid_cells(CF, keep, divisions)
    # among equally crowded cubes (with M >= 3 objectives most cubes hold one member) remove
    # the member of smallest crowding distance first, so the extremes (distance +inf) stay
    # and the archive keeps its spread; then at random
    crowd = crowding_distance(CF, jnp.where(keep, 0, _UNRANKED).astype(jnp.int32))
    sparse = jnp.where(jnp.isinf(crowd), 1.0, crowd / (1.0 + crowd))          # in [0, 1]
    tiebreak = 0.99 * (1.0 - sparse) + 0.01 * jax.random.uniform(key, (n,), CF.dtype)

    def cond(c):
        keep, _ = c
        return jnp.sum(keep) > R

    def body(c):
        keep, count = c
        i = jnp.argmax(jnp.where(keep, count + tiebreak, -1.0))
        count = count - ((cube == cube[i]) & keep).astype(jnp.int32)
        return keep.at[i].set(False), count

    keep, _ = jax.lax.while_loop(cond, body, (keep, count))
    order = jnp.argsort(~keep, stable=True)[:R]
    return CX[order], CF[order], keep[order]


@eqx.filter_jit
def _move(key, X, V, P, AX, AF, Amask, g, *, iterations, divisions, inertia, c_personal, c_global, mutation):
    """Leaders from the archive, velocity and position update with reflecting bounds, and
    turbulence.  Returns (X, V)."""
    N, d = X.shape
    k_lead, k_r, k_mut, k_dim, k_val = jax.random.split(key, 5)
    _, count = grid_cells(AF, Amask, divisions)
    logits = jnp.where(Amask, -2.0 * jnp.log(jnp.maximum(count, 1).astype(X.dtype)), -jnp.inf)
    any_leader = jnp.any(Amask)
    h = jax.random.categorical(k_lead, jnp.where(any_leader, logits, 0.0), shape=(N,))
    L = jnp.where(any_leader, AX[h], P)
    r1, r2 = jax.random.uniform(k_r, (2, N, d), X.dtype)
    V = inertia * V + c_personal * r1 * (P - X) + c_global * r2 * (L - X)
    Xn = X + V
    out = (Xn < 0.0) | (Xn > 1.0)
    Xn, V = jnp.clip(Xn, 0.0, 1.0), jnp.where(out, -V, V)
    s = jnp.maximum(0.0, 1.0 - g / (iterations * mutation)) ** 1.5 if mutation > 0 else jnp.asarray(0.0, X.dtype)
    do = jax.random.bernoulli(k_mut, s, (N,))
    j = jax.random.randint(k_dim, (N,), 0, d)
    xj = Xn[jnp.arange(N), j]
    lo, hi = jnp.maximum(xj - s, 0.0), jnp.minimum(xj + s, 1.0)
    new = lo + (hi - lo) * jax.random.uniform(k_val, (N,), X.dtype)
    Xn = Xn.at[jnp.arange(N), j].set(jnp.where(do, new, xj))
    return Xn, V


@eqx.filter_jit
def _update_best(key, X, F, feasible, P, PF, Pfeas):
    """Personal bests under constraint domination (feasible ≺ infeasible); ties 50/50."""
    Fz, PFz = jnp.where(feasible[:, None], F, 0.0), jnp.where(Pfeas[:, None], PF, 0.0)
    new_wins = jax.vmap(dominates)(Fz, PFz) & feasible & Pfeas | (feasible & ~Pfeas)
    old_wins = jax.vmap(dominates)(PFz, Fz) & feasible & Pfeas | (Pfeas & ~feasible)
    coin = jax.random.bernoulli(key, 0.5, feasible.shape)
    take = new_wins | (~old_wins & coin)
    return (jnp.where(take[:, None], X, P), jnp.where(take[:, None], F, PF), jnp.where(take, feasible, Pfeas))


def mopso(objective: Callable[[Array], Array], dimension: int, *, key, population: int = 100,
          iterations: int = 100, archive: int | None = None, grid: int = 30, inertia: float = 0.4,
          c_personal: float = 1.0, c_global: float = 1.0, mutation: float = 0.5,
          initial: Array | None = None,
          callback: Callable[[int, ParetoResult], None] | None = None) -> ParetoResult:
    """Minimise the objectives of ``objective`` over u ∈ [0, 1]^``dimension`` with MOPSO.

    Args:
        objective: u (N, d) → objectives (N, M) (minimised), evaluated once per iteration
            on the whole swarm (host call: may be jitted, vmapped or sharded).
            Non-finite entries mark a particle infeasible; so does a failed status when it
            returns ``(objectives, status)`` (integer 0 or True = success, as in `nsga2`).
        dimension: d (with a `DesignSpace`: ``space.dimension``).
        key: a `jax.random` key (the run is reproducible from it).
        population: swarm size N (Coello et al. 2004: 100).
        iterations: swarm moves after the initial evaluation.
        archive: capacity of the external archive (default N; Coello et al.: 100).
        grid: adaptive-grid divisions per objective (Coello et al.: 30); grid^M must fit
            in int32.
        inertia: w (Coello et al.: 0.4).
        c_personal, c_global: weights of the personal-best and leader terms (1 in Coello
            et al.).
        mutation: fraction of the run over which turbulence acts (Coello et al.: 0.5; 0
            switches it off).
        initial: (N, d) starting swarm (default: a Latin hypercube); velocities start at 0.
        callback: called as ``callback(iteration, result)`` after each iteration.

    Returns:
        `ParetoResult` of the final archive (every member rank 0 and feasible, crowding
        distances within it); if no particle was ever feasible, the final swarm flagged
        infeasible.  ``evaluations`` counts objective evaluations, ``history`` holds the
        archive's objectives after every iteration.
    """
    d, N, G = int(dimension), int(population), int(iterations)
    R = N if archive is None else int(archive)
    if d < 1:
        raise ValueError(f"mopso: dimension must be >= 1, got {dimension}")
    if N < 2:
        raise ValueError(f"mopso: population must be >= 2, got {population}")
    if G < 0:
        raise ValueError(f"mopso: iterations must be >= 0, got {iterations}")
    if R < 1:
        raise ValueError(f"mopso: archive capacity must be >= 1, got {archive}")
    if int(grid) < 1:
        raise ValueError(f"mopso: grid divisions must be >= 1, got {grid}")
    if not 0.0 <= mutation <= 1.0:
        raise ValueError(f"mopso: mutation fraction must be in [0, 1], got {mutation}")
    if inertia < 0 or c_personal < 0 or c_global < 0:
        raise ValueError(f"mopso: inertia, c_personal and c_global must be >= 0, got {inertia}, {c_personal}, "
                         f"{c_global}")
    key, k0 = jax.random.split(key)
    X = jnp.asarray(_initial_population(k0, initial, N, d, "mopso"), jnp.result_type(float))
    F, feas = _evaluate(objective, np.asarray(X), owner="mopso")
    M = F.shape[1]
    if float(grid) ** M >= 2 ** 31:
        raise ValueError(f"mopso: grid^M = {grid}^{M} overflows int32; use fewer grid divisions")
    Fj, feasj = jnp.asarray(np.where(feas[:, None], F, 0.0)), jnp.asarray(feas)
    V = jnp.zeros_like(X)
    P, PF, Pfeas = X, Fj, feasj
    AX, AF, Amask = jnp.zeros((R, d), X.dtype), jnp.zeros((R, M), X.dtype), jnp.zeros((R,), bool)
    key, ka = jax.random.split(key)
    AX, AF, Amask = _update_archive(ka, AX, AF, Amask, X, Fj, feasj, int(grid))
    evals = N
    history = [np.asarray(AF)[np.asarray(Amask)]]
    X_last, F_last = X, F

    def result():
        m = np.asarray(Amask)
        if not m.any():
            Fl = np.asarray(F_last, dtype=float)
            return ParetoResult(x=np.asarray(X_last), objectives=Fl, feasible=np.zeros(len(Fl), bool),
                                rank=np.zeros(len(Fl), np.int32), crowding=np.zeros(len(Fl)), evaluations=evals,
                                history=list(history))
        Fa = np.asarray(AF)[m]
        crowd = np.asarray(crowding_distance(jnp.asarray(Fa), jnp.zeros(len(Fa), jnp.int32)))
        return ParetoResult(x=np.asarray(AX)[m], objectives=Fa, feasible=np.ones(len(Fa), bool),
                            rank=np.zeros(len(Fa), np.int32), crowding=crowd, evaluations=evals,
                            history=list(history))

    for g in range(G):
        key, km, kb, ka = jax.random.split(key, 4)
        X, V = _move(km, X, V, P, AX, AF, Amask, jnp.asarray(g, X.dtype), iterations=G, divisions=int(grid),
                     inertia=float(inertia), c_personal=float(c_personal), c_global=float(c_global),
                     mutation=float(mutation))
        F, feas = _evaluate(objective, np.asarray(X), M, owner="mopso")
        evals += N
        Fj, feasj = jnp.asarray(np.where(feas[:, None], F, 0.0)), jnp.asarray(feas)
        P, PF, Pfeas = _update_best(kb, X, Fj, feasj, P, PF, Pfeas)
        AX, AF, Amask = _update_archive(ka, AX, AF, Amask, X, Fj, feasj, int(grid))
        X_last, F_last = X, F
        history.append(np.asarray(AF)[np.asarray(Amask)])
        if callback is not None:
            callback(g + 1, result())
    return result()
