"""NSGA-II multi-objective optimisation (Deb, Pratap, Agarwal & Meyarivan 2002, IEEE TEC
6(2)) on the unit cube, with the population evaluated as one batch.

    res = nsga2(lambda u: objectives(u), dimension=6, key=jax.random.key(0),
                population=200, generations=12)
    res.pareto_x, res.pareto_objectives            # the first front (NumPy)

[Li-yaw] runs NSGA-II with population 5000 × 12 generations, crossover probability 0.8
and mutation probability 0.2, every member a SIMPACK linearisation; here ``objective``
receives the whole population u (N, d) at once, so it can be a `jax.vmap` ped / jitted
function or a sharded batch helper (`jaxrail.stability.critical_speed_batch`,
`jaxrail.parallel.population_map`).

Conventions: every objective is **minimised** (negate a quantity to maximise it, e.g.
−ζ).  ``objective`` returns the objectives (N, M), or a pair ``(objectives, status)``
where ``status`` (N,) is either a boolean "feasible" flag or an integer status whose
success value is 0 (a simulation's or `critical_speed`'s ``status``: pass the success
test, e.g. ``res.converged``, when success is not 0).  A member whose objectives are not
all finite, or whose status failed, is *infeasible*: every feasible member dominates it, it is never preferred in a tournament
over a feasible one, and it never enters the reported front while feasible members
exist; it never stops the run.  Variation follows Deb's reference implementation:
binary tournaments on (rank, crowding distance), simulated binary crossover (SBX,
distribution index η_c) and polynomial mutation (η_m), both bounded to [0, 1].
Survival: non-dominated sorting of parents ∪ offspring, then crowding distance within the
last admitted front.
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxrail.design.space import latin_hypercube

__all__ = ["dominates", "nondominated_rank", "crowding_distance", "sbx_crossover", "polynomial_mutation",
           "nsga2", "ParetoResult"]

_UNRANKED = np.iinfo(np.int32).max


def dominates(fa: Float[Array, " M"], fb: Float[Array, " M"]) -> Bool[Array, ""]:
    """fa ≺ fb (minimisation): no objective worse and at least one better."""
    return jnp.all(fa <= fb) & jnp.any(fa < fb)


def _pairwise_dominates(Fa, Fb):
    """D[i, j] = Fa[i] ≺ Fb[j]."""
    return jax.vmap(jax.vmap(dominates, (None, 0)), (0, None))(Fa, Fb)


def _domination_matrix(F, feasible):
    """D[i, j] = member i dominates member j (constraint-domination for infeasible ones)."""
    Fs = jnp.where(feasible[:, None], F, 0.0)
    pareto = _pairwise_dominates(Fs, Fs)
    fi, fj = feasible[:, None], feasible[None, :]
    return (pareto & fi & fj) | (fi & ~fj)


@eqx.filter_jit
def nondominated_rank(F: Float[Array, "N M"], feasible: Bool[Array, " N"] | None = None, *,
                      n_required: int | None = None) -> Int[Array, " N"]:
    """Pareto rank of every member: 0 = non-dominated, 1 = non-dominated once front 0 is
    removed, ...  Infeasible members (``feasible`` False; default: non-finite objectives)
    rank after every feasible one, all in one front.

    ``n_required``: stop once at least this many members are ranked (the rest get
    `numpy.iinfo(int32).max`); NSGA-II's survival needs only the fronts that fill the next
    population.  Cost: N² M comparisons once (an N² boolean domination matrix), then N²/32
    word operations per front."""
    F = jnp.asarray(F)
    if F.ndim != 2:
        raise ValueError(f"nondominated_rank: F must be (N, M), got shape {F.shape}")
    N = F.shape[0]
    if feasible is None:
        feasible = jnp.all(jnp.isfinite(F), axis=1)
    D = _domination_matrix(F, feasible)
    need = N if n_required is None else min(int(n_required), N)
    count0 = jnp.sum(D, axis=0, dtype=jnp.int32)
    # dominators packed 32 to a word: Dt[j, w] bit b = D[32w + b, j]; removing a front then
    # costs N·N/32 AND + popcount operations instead of N² (measured at N = 10 000 on the
    # 2-core machine: ranking the 61 fronts that fill 5 000 places 3.9 s -> 0.73 s)
    W = -(-N // 32)
    pad = W * 32 - N
    shifts = jnp.arange(32, dtype=jnp.uint32)

    def pack(b):                                     # (W*32, ...) bool -> (W, ...) uint32
        b = b.reshape((W, 32) + b.shape[1:]).astype(jnp.uint32)
        return jnp.sum(b << shifts.reshape((1, 32) + (1,) * (b.ndim - 2)), axis=1, dtype=jnp.uint32)

    Dt = pack(jnp.pad(D, ((0, pad), (0, 0)))).T      # (N, W)

    def cond(c):
        rank, _, k = c
        return (jnp.sum(rank != _UNRANKED) < need) & (k < N)

    def body(c):
        rank, count, k = c
        front = (count == 0) & (rank == _UNRANKED)
        rank = jnp.where(front, k, rank)
        fb = pack(jnp.pad(front, (0, pad)))
        removed = jnp.sum(jax.lax.population_count(Dt & fb[None, :]), axis=1, dtype=jnp.int32)
        return rank, count - removed, k + 1

    rank0 = jnp.full((N,), _UNRANKED, jnp.int32)
    rank, _, _ = jax.lax.while_loop(cond, body, (rank0, count0, jnp.int32(0)))
    return rank


@jax.jit
def crowding_distance(F: Float[Array, "N M"], rank: Int[Array, " N"]) -> Float[Array, " N"]:
    """Deb's crowding distance within each front: for every objective, members sorted
    within their front; the two extremes get +inf, the others the sum over objectives of
    (f_next − f_prev)/(f_max − f_min) of the front.  Unranked members get 0; a front whose
    objective range is zero adds nothing for that objective."""
    N, M = F.shape
    ranked = rank != _UNRANKED
    Fz = jnp.where(ranked[:, None] & jnp.isfinite(F), F, 0.0)
    dist = jnp.zeros((N,), F.dtype)
    seg = jnp.where(ranked, rank, N).astype(jnp.int32)
    for m in range(M):
        order = jnp.lexsort((Fz[:, m], seg))
        r, f = seg[order], Fz[order, m]
        first = jnp.concatenate([jnp.array([True]), r[1:] != r[:-1]])
        last = jnp.concatenate([r[1:] != r[:-1], jnp.array([True])])
        fmax = jax.ops.segment_max(f, r, num_segments=N + 1)[r]
        fmin = jax.ops.segment_min(f, r, num_segments=N + 1)[r]
        span = fmax - fmin
        nxt = jnp.concatenate([f[1:], f[-1:]])
        prv = jnp.concatenate([f[:1], f[:-1]])
        inner = jnp.where(span > 0, (nxt - prv) / jnp.where(span > 0, span, 1.0), 0.0)
        c = jnp.where(first | last, jnp.inf, inner)
        dist = dist.at[order].add(jnp.where(r < N, c, 0.0))
    return jnp.where(ranked, dist, 0.0)


def sbx_crossover(key, p1: Float[Array, " d"], p2: Float[Array, " d"], *, eta: float = 15.0,
                  probability: float = 0.8, per_variable: float = 0.5):
    """Bounded simulated binary crossover on [0, 1]ᵈ (Deb & Agrawal 1995; the bounded form
    of Deb's NSGA-II code).  With ``probability`` the pair crosses; then each variable
    with ``per_variable`` probability.  Returns two children."""
    k_do, k_var, k_u, k_swap = jax.random.split(key, 4)
    d = p1.shape[-1]
    y1, y2 = jnp.minimum(p1, p2), jnp.maximum(p1, p2)
    gap = y2 - y1
    ok = gap > 1e-14
    gap_s = jnp.where(ok, gap, 1.0)
    u = jax.random.uniform(k_u, (d,), p1.dtype)
    e1 = 1.0 / (eta + 1.0)

    def betaq(beta):
        alpha = 2.0 - beta ** (-(eta + 1.0))
        return jnp.where(u <= 1.0 / alpha, (u * alpha) ** e1, (1.0 / (2.0 - u * alpha)) ** e1)

    c1 = 0.5 * ((y1 + y2) - betaq(1.0 + 2.0 * y1 / gap_s) * gap)
    c2 = 0.5 * ((y1 + y2) + betaq(1.0 + 2.0 * (1.0 - y2) / gap_s) * gap)
    c1, c2 = jnp.clip(c1, 0.0, 1.0), jnp.clip(c2, 0.0, 1.0)
    swap = jax.random.bernoulli(k_swap, 0.5, (d,))
    c1, c2 = jnp.where(swap, c2, c1), jnp.where(swap, c1, c2)
    do = jax.random.bernoulli(k_do, probability) & jax.random.bernoulli(k_var, per_variable, (d,)) & ok
    return jnp.where(do, c1, p1), jnp.where(do, c2, p2)


def polynomial_mutation(key, y: Float[Array, " d"], *, eta: float = 20.0, probability: float | None = None):
    """Bounded polynomial mutation on [0, 1]ᵈ (Deb & Goyal 1996), each variable with
    ``probability`` (default 1/d)."""
    d = y.shape[-1]
    pm = 1.0 / d if probability is None else float(probability)
    k_do, k_u = jax.random.split(key)
    u = jax.random.uniform(k_u, (d,), y.dtype)
    e1 = 1.0 / (eta + 1.0)
    lo_side = 2.0 * u + (1.0 - 2.0 * u) * (1.0 - y) ** (eta + 1.0)
    hi_side = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * y ** (eta + 1.0)
    dq = jnp.where(u < 0.5, lo_side ** e1 - 1.0, 1.0 - hi_side ** e1)
    do = jax.random.bernoulli(k_do, pm, (d,))
    return jnp.where(do, jnp.clip(y + dq, 0.0, 1.0), y)


def _better(rank, crowd, i, j):
    """Tournament winner of i and j: lower rank, then larger crowding distance."""
    return jnp.where((rank[i] < rank[j]) | ((rank[i] == rank[j]) & (crowd[i] >= crowd[j])), i, j)


@eqx.filter_jit
def _offspring(key, X, rank, crowd, *, eta_c, eta_m, crossover, mutation):
    N, d = X.shape
    k_t, k_c, k_m = jax.random.split(key, 3)
    n_pairs = (N + 1) // 2
    cand = jax.random.randint(k_t, (2, n_pairs, 2), 0, N)
    parents = _better(rank, crowd, cand[..., 0], cand[..., 1])          # (2, n_pairs)
    c1, c2 = jax.vmap(lambda k, a, b: sbx_crossover(k, a, b, eta=eta_c, probability=crossover))(
        jax.random.split(k_c, n_pairs), X[parents[0]], X[parents[1]])
    kids = jnp.concatenate([c1, c2])[:N]
    return jax.vmap(lambda k, y: polynomial_mutation(k, y, eta=eta_m, probability=mutation))(
        jax.random.split(k_m, N), kids)


@eqx.filter_jit
def _survivors(X, F, feasible, n_keep):
    rank = nondominated_rank(F, feasible, n_required=n_keep)
    crowd = crowding_distance(F, rank)
    order = jnp.lexsort((-crowd, rank))[:n_keep]
    return X[order], F[order], feasible[order], rank[order], crowd[order]


class ParetoResult(eqx.Module):
    """Result of `nsga2` (NumPy arrays).

    Attributes:
        x: final population in the unit cube (N, d).
        objectives: their objectives (N, M), minimised; non-finite for infeasible members.
        feasible: (N,) all objectives finite.
        rank: Pareto rank within the final population (0 = first front).
        crowding: crowding distance within its front.
        evaluations: objective evaluations in all (members).
        history: first-front objectives of each generation's population, a list of (k, M).
    """

    x: np.ndarray
    objectives: np.ndarray
    feasible: np.ndarray
    rank: np.ndarray
    crowding: np.ndarray
    evaluations: int
    history: list

    @property
    def pareto_mask(self) -> np.ndarray:
        """First front: rank 0 among the feasible members (all members when none is)."""
        return (self.rank == 0) & (self.feasible if self.feasible.any() else True)

    @property
    def pareto_x(self) -> np.ndarray:
        return self.x[self.pareto_mask]

    @property
    def pareto_objectives(self) -> np.ndarray:
        return self.objectives[self.pareto_mask]


def _survive(X, F, feasible, n_keep):
    """NumPy survivors (X, F, feasible, rank, crowding); infeasible objectives set to +inf."""
    feasible = np.asarray(feasible, bool) & np.all(np.isfinite(F), axis=1)
    out = _survivors(jnp.asarray(X), jnp.asarray(np.where(feasible[:, None], F, np.inf)), jnp.asarray(feasible),
                     n_keep)
    return tuple(np.asarray(a) for a in out)


def _evaluate(objective, X, M=None, owner="nsga2"):
    """Objectives (N, M) and feasibility (N,): finite objectives and, when ``objective``
    returns ``(F, status)``, a passing status (True, or integer 0)."""
    out = objective(jnp.asarray(X))
    status = None
    if isinstance(out, tuple):
        if len(out) != 2:
            raise ValueError(f"{owner}: objective must return F or (F, status), got a tuple of {len(out)}")
        out, status = out
    F = np.asarray(out, dtype=float)
    if F.ndim == 1:
        F = F[:, None]
    if F.ndim != 2 or F.shape[0] != X.shape[0]:
        raise ValueError(f"{owner}: objective must return shape (N, M) = ({X.shape[0]}, M) for u of shape "
                         f"{X.shape}, got {F.shape}")
    if M is not None and F.shape[1] != M:
        raise ValueError(f"{owner}: objective returned {F.shape[1]} objectives, first call returned {M}")
    feasible = np.all(np.isfinite(F), axis=1)
    if status is not None:
        st = np.asarray(status)
        if st.shape != (X.shape[0],):
            raise ValueError(f"{owner}: status must have shape ({X.shape[0]},), got {st.shape}")
        if st.dtype == bool:
            feasible = feasible & st
        elif np.issubdtype(st.dtype, np.integer):
            feasible = feasible & (st == 0)
        else:
            raise ValueError(f"{owner}: status must be boolean (feasible) or integer (0 = success), got {st.dtype}")
    return F, feasible


def _initial_population(key, initial, N, d, owner):
    """The starting population (N, d): a Latin hypercube, or ``initial`` checked."""
    if initial is None:
        return np.asarray(latin_hypercube(key, N, d))
    X = np.asarray(initial, dtype=float)
    if X.shape != (N, d):
        raise ValueError(f"{owner}: initial must have shape ({N}, {d}), got {X.shape}")
    if not np.all((X >= 0) & (X <= 1)):
        raise ValueError(f"{owner}: initial must lie in the unit cube [0, 1]^d")
    return X


def nsga2(objective: Callable[[Array], Array], dimension: int, *, key, population: int = 100,
          generations: int = 50, crossover: float = 0.8, mutation: float | None = None,
          eta_crossover: float = 15.0, eta_mutation: float = 20.0, initial: Array | None = None,
          callback: Callable[[int, ParetoResult], None] | None = None) -> ParetoResult:
    """Minimise the objectives of ``objective`` over u ∈ [0, 1]^``dimension``.

    Args:
        objective: u (N, d) → objectives (N, M) (minimised), evaluated once per generation
            on the whole population (host call: may be jitted, vmapped or sharded).
            Non-finite entries mark a member infeasible; so does a failed status when it
            returns ``(objectives, status)`` (see the module docstring).
        dimension: d (with a `DesignSpace`: ``space.dimension``).
        key: a `jax.random` key (the run is reproducible from it).
        population: N (even numbers pair every parent; Deb uses multiples of 4).
        generations: offspring generations after the initial population.
        crossover: probability that a pair crosses ([Li-yaw]: 0.8).
        mutation: per-variable mutation probability (default 1/d; [Li-yaw] quotes 0.2).
        eta_crossover, eta_mutation: SBX and mutation distribution indices (Deb: 15–20).
        initial: (N, d) starting population (default: a Latin hypercube).
        callback: called as ``callback(generation, result)`` after each generation.

    Returns:
        `ParetoResult` of the final population.
    """
    d, N, G = int(dimension), int(population), int(generations)
    if d < 1:
        raise ValueError(f"nsga2: dimension must be >= 1, got {dimension}")
    if N < 4:
        raise ValueError(f"nsga2: population must be >= 4, got {population}")
    if G < 0:
        raise ValueError(f"nsga2: generations must be >= 0, got {generations}")
    if not 0.0 <= crossover <= 1.0:
        raise ValueError(f"nsga2: crossover probability must be in [0, 1], got {crossover}")
    if mutation is not None and not 0.0 <= mutation <= 1.0:
        raise ValueError(f"nsga2: mutation probability must be in [0, 1], got {mutation}")
    key, k0 = jax.random.split(key)
    X = _initial_population(k0, initial, N, d, "nsga2")
    F, ok = _evaluate(objective, X)
    M = F.shape[1]
    evals = N
    X, F, feas, rank, crowd = _survive(X, F, ok, N)
    history = []

    def result():
        return ParetoResult(x=X, objectives=F, feasible=feas, rank=rank, crowding=crowd, evaluations=evals,
                            history=list(history))

    history.append(F[(rank == 0) & feas])
    for g in range(G):
        key, kg = jax.random.split(key)
        Y = np.asarray(_offspring(kg, jnp.asarray(X), jnp.asarray(rank), jnp.asarray(crowd), eta_c=eta_crossover,
                                  eta_m=eta_mutation, crossover=crossover, mutation=mutation))
        FY, okY = _evaluate(objective, Y, M)
        evals += N
        X, F, feas, rank, crowd = _survive(np.concatenate([X, Y]), np.concatenate([F, FY]),
                                           np.concatenate([feas, okY]), N)
        history.append(F[(rank == 0) & feas])
        if callback is not None:
            callback(g + 1, result())
    return result()
