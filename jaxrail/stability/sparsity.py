"""Sparsity of the state matrix A = ∂rhs/∂x and compressed (coloured) Jacobians.

A vehicle's state matrix is sparse: a wheelset's creep forces depend on its own states
and those of its bogie frame, a frame's on its wheelsets and the carbody (the lateral
high-speed car: 193 non-zeros in 40 × 40).  Columns with disjoint row sets can share one
forward-mode tangent (Curtis, Powell & Reid 1974, "On the estimation of sparse Jacobian
matrices", IMA J. Appl. Math. 13): with a column colouring of c colours a Jacobian costs
c Jacobian-vector products instead of m.

The pattern is numerical: the union of the non-zeros of A over a few speeds and over
copies of the model whose every floating-point parameter is scaled by a random factor,
so couplings that vanish for one parameter set by coincidence are kept.  It must be
computed from a concrete model (outside jit/vmap) and is passed as a static argument.
A coupling that appears only for parameter values outside that sample (e.g. a leaf that is
exactly zero in the base model) would be dropped: `critical_speed` verifies its result on
the exact rhs (an exact Jacobian-vector product), so such a model shows as status 4, not
as a wrong speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxrail.stability._common import check_model
from jaxrail.stability.linearize import linearize, state_indices

__all__ = ["Sparsity", "jacobian_sparsity", "column_colouring"]

#: Leaves with at most this many elements count as parameters and are rescaled at random.
_PERTURBED_SIZE = 16


def column_colouring(pattern: np.ndarray) -> np.ndarray:
    """Greedy column colouring of a boolean (rows, cols) pattern: columns of one colour
    share no non-zero row.  Columns are coloured in order of decreasing count of
    non-zeros (the largest-first heuristic), each with the lowest free colour.

    Returns:
        colours: int array (cols,), values 0 … c − 1.
    """
    P = np.asarray(pattern, dtype=bool)
    if P.ndim != 2:
        raise ValueError(f"column_colouring: pattern must be 2-D, got shape {P.shape}")
    colours = -np.ones(P.shape[1], dtype=int)
    rows_of: list[np.ndarray] = []
    for j in np.argsort(-P.sum(axis=0), kind="stable"):
        for c, used in enumerate(rows_of):
            if not np.any(used & P[:, j]):
                colours[j] = c
                used |= P[:, j]
                break
        else:
            colours[j] = len(rows_of)
            rows_of.append(P[:, j].copy())
    return colours


@dataclass(frozen=True, eq=False)
class Sparsity:
    """Static (hashable) sparsity pattern of the state matrix over chosen states.

    Attributes:
        states: the state indices (rows and columns, in order).
        pattern_bytes, shape: the boolean pattern, packed (use `pattern`).
    """

    states: tuple[int, ...]
    pattern_bytes: bytes
    shape: tuple[int, int]

    @staticmethod
    def from_pattern(pattern: np.ndarray, states) -> "Sparsity":
        P = np.asarray(pattern, dtype=bool)
        states = tuple(int(i) for i in states)
        if P.shape != (len(states), len(states)):
            raise ValueError(f"Sparsity: pattern shape {P.shape} does not match {len(states)} states")
        return Sparsity(states, np.packbits(P).tobytes(), P.shape)

    @property
    def pattern(self) -> np.ndarray:
        n = self.shape[0] * self.shape[1]
        bits = np.unpackbits(np.frombuffer(self.pattern_bytes, dtype=np.uint8))[:n]
        return bits.reshape(self.shape).astype(bool)

    @property
    def nnz(self) -> int:
        return int(self.pattern.sum())

    @property
    def n_colours(self) -> int:
        return int(column_colouring(self.pattern).max()) + 1

    def block(self, rows, cols) -> np.ndarray:
        """The pattern of ∂rhs[rows]/∂x[cols] (global state indices)."""
        pos = {s: i for i, s in enumerate(self.states)}
        try:
            r = [pos[int(i)] for i in rows]
            c = [pos[int(j)] for j in cols]
        except KeyError as e:
            raise ValueError(f"Sparsity: state {e.args[0]} is not among the pattern's states") from None
        return self.pattern[np.ix_(r, c)]

    def __hash__(self):
        return hash((self.states, self.pattern_bytes, self.shape))

    def __eq__(self, other):
        return (isinstance(other, Sparsity) and self.states == other.states
                and self.pattern_bytes == other.pattern_bytes and self.shape == other.shape)

    def __repr__(self):
        m = self.shape[0]
        return f"Sparsity({m}×{m}, nnz={self.nnz}, colours={self.n_colours})"


def jacobian_sparsity(model, *, states=None, speeds=(20.0, 80.0, 200.0), samples: int = 3, scale: float = 0.2,
                      seed: int = 0, extra_models=()) -> Sparsity:
    """Sparsity pattern of A = ∂rhs/∂x (at the model's trivial equilibrium) over ``states``.

    Union of A ≠ 0 at every speed of ``speeds`` [m/s] for the model, for ``samples``
    copies with every element of each small floating-point leaf (≤ `_PERTURBED_SIZE`
    elements: the parameters) multiplied by an independent factor U(1 − scale,
    1 + scale), and for every model in ``extra_models`` (e.g. other members of a
    population).  Larger leaves (contact tables, profile grids) are data and stay as
    they are: scaling a grid element-wise would break its monotonicity.  Call outside
    jit/vmap (the model must be concrete).

    Returns:
        `Sparsity` — pass as ``sparsity=`` to `speed_expansion` / `critical_speed`.
    """
    check_model(model)
    idx = np.asarray(state_indices(model, states), dtype=int)
    rng = np.random.default_rng(seed)
    models = [model, *extra_models]
    for _ in range(int(samples)):
        leaves, treedef = jax.tree_util.tree_flatten(model)
        leaves = [lf * jnp.asarray(rng.uniform(1 - scale, 1 + scale, np.shape(lf)), jnp.result_type(lf))
                  if eqx.is_inexact_array(lf) and lf.size <= _PERTURBED_SIZE else lf for lf in leaves]
        models.append(jax.tree_util.tree_unflatten(treedef, leaves))
    P = np.zeros((idx.size, idx.size), dtype=bool)
    for m in models:
        for v in speeds:
            try:
                from jaxrail._validate import skip_validation
                with skip_validation():   # the rescaled probes may leave a leaf's range (e.g. Polach kA > 1)
                    A = np.asarray(jax.device_get(linearize(m, float(v), states=tuple(int(i) for i in idx))))
            except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError) as e:
                raise ValueError("jacobian_sparsity needs a concrete model: call it outside jit/vmap "
                                 "(e.g. on the base design of a population)") from e
            if not np.all(np.isfinite(A)):
                raise ValueError(f"jacobian_sparsity: non-finite state matrix at speed {v} m/s")
            P |= A != 0
    return Sparsity.from_pattern(P, idx)
