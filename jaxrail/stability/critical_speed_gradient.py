"""The linear critical speed together with its exact gradient, as one compiled program.

``jax.grad`` of `critical_speed` already gives the exact gradient (implicit-function theorem
on the Hopf system, see `critical_speed`); this module packages it so that every caller of
the same model and options compiles **the same program**: the CLI's ``critical-speed
--grad``, a notebook and a test then share one entry of the persistent compilation cache
(docs/conventions.md, "Compile time") instead of each tracing its own ``jax.grad`` of its
own lambda.  The second derivatives of the vehicle model make this one of the costliest
compiles of the library (about 90–130 s for the high-speed car on the 2-core CPU).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx

from jaxrail.stability.critical_speed import CriticalSpeed, critical_speed

__all__ = ["critical_speed_gradient"]


def critical_speed_gradient(model, *, threshold: float = 0.0, bracket=(10.0, 200.0), n_sweep: int = 12,
                            **options: Any) -> tuple[CriticalSpeed, Any]:
    """`critical_speed` and d v_crit / d(model), every inexact array leaf, in one program.

    Args:
        model: any jaxrail model (as `critical_speed`).
        threshold, bracket, n_sweep: as `critical_speed` (bracket in m/s).
        **options: further keyword options of `critical_speed` (hashable values: they are
            compile-time constants of the program; pass an ``x_eq`` array through
            `critical_speed` itself).

    Returns:
        ``(result, grad)``: the `CriticalSpeed` and a pytree shaped like ``model`` holding
        ∂v_crit/∂leaf [m/s per unit of the leaf] (``None`` for non-differentiable leaves).
        The gradient is meaningful only where ``result.converged``; elsewhere it is that of
        the best estimate (e.g. zero at a clamped bracket end).

    Example:
        >>> r, g = critical_speed_gradient(model, bracket=(20.0, 400.0))
        >>> g.params.yaw_damper.damper.damping      # m/s per N s/m
    """
    opts = dict(threshold=float(threshold), bracket=tuple(float(b) for b in bracket), n_sweep=int(n_sweep),
                **options)
    try:
        key = tuple(sorted(opts.items()))
        hash(key)
    except TypeError as e:
        raise TypeError(f"critical_speed_gradient: every option must be hashable (a compile-time constant); "
                        f"got {opts!r}") from e
    return _value_and_gradient(model, key)


@eqx.filter_jit
def _value_and_gradient(model, options: tuple):
    def speed(m):
        r = critical_speed(m, **dict(options))
        return r.speed, r

    (_, result), grad = eqx.filter_value_and_grad(speed, has_aux=True)(model)
    return result, grad
