"""Autonomous vector fields f(x, p) with one continuation parameter p.

Everything in `jaxrail.stability.nonlinear` works on a `Field`: the rhs of a model with
one scalar parameter p pulled out of it — the forward speed V [m/s] (`SpeedField`), any
array leaf of the model (`ParameterField`, the setter of `jaxrail.design.Parameter`), or
a plain function (`FunctionField`, e.g. a normal form).  A `Field` is an equinox pytree:
its array leaves (the model's parameters) are what `jax.grad` of a nonlinear critical
speed differentiates.
"""

from __future__ import annotations

import abc
from typing import Any, Callable

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = ["Field", "SpeedField", "ParameterField", "FunctionField", "as_field"]


class Field(eqx.Module):
    """Abstract autonomous vector field ``f(x, p)``: state x (n,), scalar parameter p."""

    @abc.abstractmethod
    def __call__(self, x: Float[Array, " n"], p: Float[Array, ""]) -> Float[Array, " n"]:
        ...

    @abc.abstractmethod
    def equilibrium_guess(self, p) -> Float[Array, " n"]:
        """A starting state for the equilibrium at p."""

    @property
    def state_names(self) -> tuple[str, ...]:
        n = self.equilibrium_guess(jnp.ones(())).shape[0]
        return tuple(f"x{i}" for i in range(n))

    @property
    def parameter_name(self) -> str:
        return "p"

    def positions(self, n: int) -> np.ndarray:
        """Indices of the position-like states (amplitudes and sections are set on them):
        the first half of the n states unless the model's layout says otherwise."""
        return np.arange(max(1, n // 2))


class SpeedField(Field):
    """The model's rhs on a track, with the forward speed V [m/s] as the parameter.

    Attributes:
        model: a jaxrail model (``rhs(t, x, args)``, ``inputs(speed, track)``).
        track: ``None`` (ideal straight track) or a track without irregularities (the
            field must be autonomous: a curve of constant radius, or straight).
    """

    model: Any
    track: Any = None

    def __call__(self, x, p):
        args = self.model.inputs(p, self.track) if self.track is not None else self.model.inputs(p)
        return self.model.rhs(jnp.zeros((), x.dtype), x, args)

    def equilibrium_guess(self, p):
        args = self.model.inputs(p, self.track) if self.track is not None else self.model.inputs(p)
        return jnp.asarray(self.model.equilibrium_state(args))

    @property
    def state_names(self):
        return tuple(self.model.layout.names)

    @property
    def parameter_name(self):
        return "speed"

    def positions(self, n: int) -> np.ndarray:
        return _layout_positions(self.model, n)


class ParameterField(Field):
    """The model's rhs at a fixed speed, with the array leaf ``where(model)`` as parameter.

    Attributes:
        model: a jaxrail model.
        where: ``where(model)`` → the scalar array leaf that p replaces (as in
            `equinox.tree_at` and `jaxrail.design.Parameter.where`).
        speed: forward speed V [m/s].
        track: as in `SpeedField`.
        name: the parameter's name for reports.
    """

    model: Any
    where: Callable = eqx.field(static=True)
    speed: Array
    track: Any = None
    name: str = eqx.field(static=True, default="parameter")

    def _model(self, p):
        return eqx.tree_at(self.where, self.model, jnp.asarray(p, dtype=jnp.result_type(float)))

    def __call__(self, x, p):
        m = self._model(p)
        args = m.inputs(self.speed, self.track) if self.track is not None else m.inputs(self.speed)
        return m.rhs(jnp.zeros((), x.dtype), x, args)

    def equilibrium_guess(self, p):
        m = self._model(p)
        args = m.inputs(self.speed, self.track) if self.track is not None else m.inputs(self.speed)
        return jnp.asarray(m.equilibrium_state(args))

    @property
    def state_names(self):
        return tuple(self.model.layout.names)

    @property
    def parameter_name(self):
        return self.name

    def positions(self, n: int) -> np.ndarray:
        return _layout_positions(self.model, n)


class FunctionField(Field):
    """``fn(x, p, theta)`` as a field; ``theta`` is a pytree of differentiable parameters.

    Attributes:
        fn: the vector field (static).
        theta: its parameters (array leaves are differentiated by `jax.grad`).
        n: state dimension.
        names: optional state names.
    """

    fn: Callable = eqx.field(static=True)
    theta: Any
    n: int = eqx.field(static=True)
    names: tuple[str, ...] | None = eqx.field(static=True, default=None)

    def __call__(self, x, p):
        return self.fn(x, p, self.theta)

    def equilibrium_guess(self, p):
        return jnp.zeros((self.n,), jnp.result_type(float))

    @property
    def state_names(self):
        return self.names if self.names is not None else tuple(f"x{i}" for i in range(self.n))


def _layout_positions(model, n: int) -> np.ndarray:
    try:
        idx = np.asarray(model.layout.select(kind="position"), dtype=int)
    except Exception:  # a model without a typed layout
        idx = np.zeros((0,), int)
    return idx if idx.size else np.arange(max(1, n // 2))


def as_field(system, *, track=None) -> Field:
    """A `Field` as given, or the `SpeedField` of a jaxrail model (``rhs``/``inputs``)."""
    if isinstance(system, Field):
        return system
    if hasattr(system, "rhs") and hasattr(system, "inputs"):
        return SpeedField(system, track)
    raise TypeError("expected a jaxrail model (rhs, inputs) or a jaxrail.stability.nonlinear.Field, "
                    f"got {type(system).__name__}")
