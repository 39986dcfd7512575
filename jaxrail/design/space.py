"""Design spaces: named model parameters with bounds, the unit cube they map from, and
Latin-hypercube / uniform sampling.

    space = DesignSpace([
        Parameter("yaw damper c", lambda m: m.params.yaw_damper.damper.damping, 2e5, 2e6, log=True),
        Parameter("primary kx", lambda m: m.params.primary.kx, 1e7, 1e8),
    ])
    u = space.sample(jax.random.key(0), 256)          # (256, 2) in [0, 1]²
    models = jax.vmap(lambda ui: space.apply(model, ui))(u)   # or apply inside a vmapped study

Optimisers and global sensitivity methods work on the unit cube u ∈ [0, 1]ᵈ; ``values``
maps it to physical values θ (SI units, as the model stores them):
θ = low + u (high − low), or with ``log=True`` θ = low (high/low)ᵘ (for parameters
spanning decades, e.g. damping 200–2000 kN s/m).  A parameter may address a leaf of any
shape (e.g. the stiffness of every primary spring): the scalar value is broadcast to it.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = ["Parameter", "DesignSpace", "latin_hypercube"]


def latin_hypercube(key, n: int, d: int) -> Float[Array, "n d"]:
    """``n`` points of a Latin hypercube in [0, 1]ᵈ (McKay, Beckman & Conover 1979): in every
    dimension each of the n strata [k/n, (k+1)/n) holds exactly one point, uniform inside it,
    the strata of the dimensions paired by independent random permutations."""
    k_perm, k_off = jax.random.split(key)
    strata = jax.vmap(lambda k: jax.random.permutation(k, n))(jax.random.split(k_perm, d)).T   # (n, d)
    return (strata + jax.random.uniform(k_off, (n, d), jnp.result_type(float))) / n


def _as_float(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return x        # reported with the parameter's name by Parameter.__check_init__


class Parameter(eqx.Module):
    """One design variable.

    Attributes:
        name: label for tables and plots (also used in error messages).
        where: ``where(model)`` → the array leaf to set (as in `equinox.tree_at`).
        low, high: bounds in the leaf's SI unit, low < high.
        log: sample and optimise log θ (requires low > 0).
    """

    name: str = eqx.field(static=True)
    where: Callable = eqx.field(static=True)
    low: float = eqx.field(static=True, converter=_as_float)
    high: float = eqx.field(static=True, converter=_as_float)
    log: bool = eqx.field(static=True, default=False, converter=bool)

    def __check_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Parameter.name must be a non-empty string, got {self.name!r}")
        if not callable(self.where):
            raise TypeError(f"Parameter {self.name!r}: where must be a callable model -> leaf")
        for field in ("low", "high"):
            if not isinstance(getattr(self, field), float):
                raise TypeError(f"Parameter {self.name!r}: {field} must be a real number, got "
                                f"{getattr(self, field)!r}")
        lo, hi = self.low, self.high
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"Parameter {self.name!r}: bounds must be finite with low < high, got "
                             f"low={self.low}, high={self.high}")
        if self.log and lo <= 0:
            raise ValueError(f"Parameter {self.name!r}: log=True needs low > 0, got low={self.low}")


class DesignSpace(eqx.Module):
    """An ordered set of `Parameter` s: the map u ∈ [0, 1]ᵈ → model."""

    parameters: tuple[Parameter, ...] = eqx.field(static=True)

    def __init__(self, parameters: Sequence[Parameter]):
        parameters = tuple(parameters)
        if not parameters:
            raise ValueError("DesignSpace needs at least one Parameter")
        for p in parameters:
            if not isinstance(p, Parameter):
                raise TypeError(f"DesignSpace: expected Parameter objects, got {type(p).__name__}")
        names = [p.name for p in parameters]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"DesignSpace: duplicate parameter names {dup}")
        self.parameters = parameters

    @property
    def dimension(self) -> int:
        return len(self.parameters)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    def _bounds(self, dtype):
        lo = jnp.asarray([math.log(p.low) if p.log else p.low for p in self.parameters], dtype)
        hi = jnp.asarray([math.log(p.high) if p.log else p.high for p in self.parameters], dtype)
        log = jnp.asarray([p.log for p in self.parameters])
        return lo, hi, log

    def _check_last_axis(self, a, what):
        if a.ndim < 1 or a.shape[-1] != self.dimension:
            raise ValueError(f"DesignSpace: {what} must have a last axis of size {self.dimension} "
                             f"({', '.join(self.names)}), got shape {a.shape}")

    def values(self, u: Float[Array, "... d"]) -> Float[Array, "... d"]:
        """Physical values θ [SI] of unit-cube points u (any leading axes)."""
        u = jnp.asarray(u, jnp.result_type(float))
        self._check_last_axis(u, "u")
        lo, hi, log = self._bounds(u.dtype)
        z = lo + u * (hi - lo)
        return jnp.where(log, jnp.exp(z), z)

    def unit(self, theta: Float[Array, "... d"]) -> Float[Array, "... d"]:
        """Inverse of `values`: unit-cube coordinates of physical values θ."""
        theta = jnp.asarray(theta, jnp.result_type(float))
        self._check_last_axis(theta, "theta")
        lo, hi, log = self._bounds(theta.dtype)
        z = jnp.where(log, jnp.log(jnp.where(log, theta, 1.0)), theta)
        return (z - lo) / (hi - lo)

    def apply(self, model, u: Float[Array, " d"]):
        """``model`` with every parameter's leaf set to its value at u (one design;
        vmap-safe and differentiable in u).  A scalar value fills a leaf of any shape."""
        theta = self.values(u)
        if theta.ndim != 1:
            raise ValueError(f"DesignSpace.apply takes one design u of shape ({self.dimension},), got "
                             f"{theta.shape}; vmap it for a population")
        return self.apply_values(model, theta)

    def apply_values(self, model, theta: Float[Array, " d"]):
        """``model`` with the leaves set to physical values θ (one design)."""
        theta = jnp.asarray(theta)
        for i, p in enumerate(self.parameters):
            try:
                leaf = p.where(model)
            except Exception as e:  # noqa: BLE001 — re-raised with the parameter's name
                raise ValueError(f"Parameter {p.name!r}: where(model) failed: {e}") from e
            if not eqx.is_array(leaf) and not isinstance(leaf, (float, int)):
                raise TypeError(f"Parameter {p.name!r}: where(model) must select an array leaf, got "
                                f"{type(leaf).__name__}")
            shape, dtype = jnp.shape(leaf), jnp.result_type(leaf)
            if not jnp.issubdtype(dtype, jnp.inexact):
                raise TypeError(f"Parameter {p.name!r}: the selected leaf has dtype {dtype}; a design "
                                f"variable must be a float leaf")
            model = eqx.tree_at(p.where, model, jnp.broadcast_to(theta[i].astype(dtype), shape))
        from jaxrail._validate import validate
        return validate(model)   # concrete designs are checked like constructors (traced: skipped)

    def sample(self, key, n: int, method: str = "lhs") -> Float[Array, "n d"]:
        """``n`` unit-cube points: ``"lhs"`` (Latin hypercube: in every dimension each of
        the n equal strata holds exactly one point, placed uniformly inside it) or
        ``"uniform"`` (independent uniform)."""
        n = int(n)
        if n < 1:
            raise ValueError(f"DesignSpace.sample: n must be >= 1, got {n}")
        d = self.dimension
        if method == "uniform":
            return jax.random.uniform(key, (n, d), jnp.result_type(float))
        if method != "lhs":
            raise ValueError(f"DesignSpace.sample: method must be 'lhs' or 'uniform', got {method!r}")
        return latin_hypercube(key, n, d)

    def table(self, u) -> str:
        """The designs u (n, d) as a text table of physical values."""
        import numpy as np

        th = np.atleast_2d(np.asarray(self.values(u)))
        head = "  ".join(f"{nm:>14.14s}" for nm in self.names)
        rows = ["  ".join(f"{v:14.5g}" for v in r) for r in th]
        return "\n".join([head] + rows)
