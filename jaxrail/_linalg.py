"""Dense linear algebra that is safe to batch on XLA:CPU.

Why this module exists
----------------------
jaxlib's CPU LAPACK kernels (``geev``, ``getrf``, ``getrs``, ... in jaxlib ≤ 0.10) split a
*batched* call into chunks, schedule the chunks on XLA's intra-op thread pool and block
the calling pool thread until they finish (``jax::ParallelBatchMap`` →
``BlockingCounter::Wait``).  When the executor runs as many independent batched LAPACK
calls at once as the pool has threads (two on the 2-core CI machine: two independent
``eig`` nodes of one program, or one per device with two CPU devices), every pool thread
waits for chunks that no free thread can run: the process hangs with idle CPUs.  This is
the hang JAX-NOTES.md and ``docs/conventions.md`` record for batched ``eig`` (seen with
1000 and 100 designs; gdb shows both ``tf_XLAEigen`` threads parked in
``ParallelBatchMap`` under ``lapack_dgeev_ffi``).  jaxlib 0.11 compiles the parallel path
out of open-source builds.

The functions here give every LAPACK call a batch of one on the CPU backend: under
`jax.vmap` they become a `jax.lax.map` (a sequential loop) over the batch, through
`jax.custom_batching.custom_vmap`.  A batch-of-one call runs inline on the calling thread,
so nothing waits on the pool; measured on the 2-core machine the loop is as fast as the
batched kernel (40×40 ``eigvals``: 3 980/s vs 3 940/s), and with two CPU devices it scales
(6 300/s) where the batched kernel deadlocks.  On GPU/TPU the plain batched call is used.

The sequential variants are *primal-only*: they carry no derivative rule, so use them on
values that are not differentiated (stop-gradient inputs, or inside a `jax.custom_jvp`
whose rule is written separately, as `jaxrail.stability.modes.eig` does).

`solve_small` is a different tool: a pure-``jnp`` Gaussian elimination with partial
pivoting for small systems (n ≤ 8) in hot paths, which vectorises across a vmapped batch,
is differentiable, and uses no LAPACK at all.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jax.custom_batching import custom_vmap
from jaxtyping import Array, Float

__all__ = ["eig", "eigvals", "solve", "inv", "lu_factor", "lu_solve", "solve_small", "sequential_on_cpu"]


def _masked(fn):
    """fn(*args, active): ``fn(*args)`` where ``active``, zeros (skipped) elsewhere."""

    def body(*args_and_mask):
        *args, active = args_and_mask
        out_shape = jax.eval_shape(fn, *args)

        def zeros(*a):
            # a zero derived from the input, so that under shard_map both branches carry the
            # same varying-manual-axes type
            x0 = jnp.real(jnp.ravel(a[0])[0])
            z = jnp.where(jnp.isfinite(x0), x0, 0) * 0
            return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype) + z.astype(s.dtype), out_shape)

        return jax.lax.cond(active, lambda *a: fn(*a), zeros, *args)

    return body


def _sequential(fn):
    """``fn(*args, active)`` with a vmap rule that loops over the batch (`jax.lax.map`);
    inside the loop each call is unbatched, so ``active = False`` really skips it."""
    body = _masked(fn)

    @custom_vmap
    def seq(*args):
        return body(*args)

    @seq.def_vmap
    def _rule(axis_size, in_batched, *args):
        full = tuple(a if b else jnp.broadcast_to(a, (axis_size,) + jnp.shape(a)) for a, b in zip(args, in_batched))
        out = jax.lax.map(lambda xs: seq(*xs), full)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return seq


def sequential_on_cpu(fn, core_ndims: tuple[int, ...] = (2,)):
    """Wrap an array function (positional array arguments only) so that, on the CPU
    backend, `jax.vmap` of it is a sequential loop of unbatched calls (see the module
    docstring); elsewhere it is ``fn`` itself.

    ``core_ndims``: the rank of each argument for one problem (2 for a matrix, 1 for a
    vector).  Extra leading axes on the arguments are a batch too (as in `jnp.linalg`):
    they are mapped with `jax.vmap`, so they also loop.  The wrapper takes a keyword
    ``where`` (bool, broadcast against the batch): on CPU the call is skipped (zeros
    returned) where it is False — inside a vmapped `jax.lax.while_loop` this stops
    finished batch members from paying for the kernel; elsewhere the result is zeroed.
    The result is primal-only on CPU."""
    seq = _sequential(fn)

    def call(masked, *args_and_mask):
        *args, active = args_and_mask
        if jax.default_backend() == "cpu":
            return seq(*args, active)
        out = fn(*args)
        if not masked:  # no where=: the plain kernel, no select on the outputs
            return out
        return jax.tree_util.tree_map(lambda o: jnp.where(active, o, jnp.zeros_like(o)), out)

    def wrapped(*args, where=None):
        args = tuple(jnp.asarray(a) for a in args)
        if len(args) != len(core_ndims):
            raise TypeError(f"expected {len(core_ndims)} array arguments, got {len(args)}")
        batch = args[0].shape[:args[0].ndim - core_ndims[0]]
        for a, k in zip(args, core_ndims):
            if a.ndim < k or a.shape[:a.ndim - k] != batch:
                raise ValueError(f"argument shapes {[x.shape for x in args]} do not share the batch shape {batch}")
        active = jnp.broadcast_to(jnp.asarray(True if where is None else where, bool), batch)
        f = functools.partial(call, where is not None)
        for _ in batch:
            f = jax.vmap(f)
        return f(*args, active)

    wrapped.__name__ = getattr(fn, "__name__", "sequential")
    wrapped.__doc__ = fn.__doc__
    return wrapped


def _eig(A):
    return jnp.linalg.eig(A)


def _eigvals(A):
    return jnp.linalg.eigvals(A)


def _solve(A, b):
    return jnp.linalg.solve(A, b)


def _inv(A):
    return jnp.linalg.inv(A)


def _lu_factor(A):
    return jsl.lu_factor(A)


def _lu_solve(lu, piv, b, trans):
    return jsl.lu_solve((lu, piv), b, trans=trans)


_eig_cpu = sequential_on_cpu(_eig)
_eigvals_cpu = sequential_on_cpu(_eigvals)
_solve_cpu = sequential_on_cpu(_solve, (2, 1))
_inv_cpu = sequential_on_cpu(_inv)
_lu_factor_cpu = sequential_on_cpu(_lu_factor)
_lu_solve_cpu = {(t, nd): sequential_on_cpu(lambda lu, piv, b, t=t: _lu_solve(lu, piv, b, t), (2, 1, nd))
                 for t in (0, 1, 2) for nd in (1, 2)}


def eig(A: Float[Array, "m m"], *, where=None):
    """(eigenvalues, right eigenvectors) as `jnp.linalg.eig` (primal-only on CPU;
    ``where`` as `sequential_on_cpu`)."""
    return _eig_cpu(A, where=where)


def eigvals(A: Float[Array, "m m"], *, where=None):
    """Eigenvalues as `jnp.linalg.eigvals` (primal-only on CPU; ``where`` as
    `sequential_on_cpu`)."""
    return _eigvals_cpu(A, where=where)


def solve(A, b, *, where=None):
    """x with A x = b, A (..., m, m) and a vector right-hand side b (..., m), as
    `jnp.linalg.solve` (primal-only on CPU; ``where`` as `sequential_on_cpu`)."""
    return _solve_cpu(A, b, where=where)


def inv(A, *, where=None):
    """A⁻¹ as `jnp.linalg.inv` (primal-only on CPU)."""
    return _inv_cpu(A, where=where)


def lu_factor(A, *, where=None):
    """(lu, piv) as `jax.scipy.linalg.lu_factor` (primal-only on CPU)."""
    return _lu_factor_cpu(A, where=where)


def lu_solve(lu_and_piv, b, trans: int = 0, *, where=None):
    """As `jax.scipy.linalg.lu_solve` (``trans`` 0: A x = b, 1: Aᵀx = b, 2: Aᴴx = b);
    ``b`` a vector (m,) or a matrix of right-hand sides (m, k)."""
    lu, piv = lu_and_piv
    b = jnp.asarray(b)
    if b.ndim not in (1, 2):
        raise ValueError(f"lu_solve: b must be (m,) or (m, k) per member, got shape {b.shape}")
    return _lu_solve_cpu[(int(trans), b.ndim)](lu, piv, b, where=where)


def solve_small(A: Float[Array, "n n"], b: Float[Array, " n"]) -> Float[Array, " n"]:
    """x with A x = b by Gaussian elimination with partial pivoting, unrolled for a static
    small n (≤ 8): pure ``jnp`` (no LAPACK call), vectorised under `jax.vmap`,
    differentiable by ordinary autodiff.  A singular A gives non-finite entries."""
    n = A.shape[-1]
    if A.shape != (n, n) or b.shape != (n,):
        raise ValueError(f"solve_small: need A (n, n) and b (n,), got {A.shape} and {b.shape}")
    if n > 8:
        raise ValueError(f"solve_small is for n <= 8 (got {n}); use jaxrail._linalg.solve")
    M = jnp.concatenate([A, b[:, None]], axis=1)
    rows = jnp.arange(n)
    for k in range(n):
        # pivot: the largest |entry| of column k among rows k..n-1
        col = jnp.where(rows >= k, jnp.abs(M[:, k]), -1.0)
        p = jnp.argmax(col)
        rk, rp = M[k], M[p]
        M = M.at[p].set(rk).at[k].set(rp)
        f = jnp.where(rows > k, M[:, k] / M[k, k], 0.0)
        M = M - f[:, None] * M[k][None, :]
    x = jnp.zeros((n,), M.dtype)
    for k in range(n - 1, -1, -1):
        s = M[k, n] - jnp.dot(M[k, k + 1:n], x[k + 1:n])
        x = x.at[k].set(s / M[k, k])
    return x
