"""Bifurcation diagrams: the equilibrium with its stability, the hunting-cycle branch and
its folds, in one pytree (`jaxrail.plot.plot_bifurcation` draws it)."""

from __future__ import annotations

import equinox as eqx
import numpy as np

from jaxrail.stability.nonlinear.continuation import Branch, equilibrium_branch
from jaxrail.stability.nonlinear.critical import NonlinearCriticalSpeed, nonlinear_critical_speed
from jaxrail.stability.nonlinear.field import as_field

__all__ = ["BifurcationDiagram", "bifurcation_diagram"]


class BifurcationDiagram(eqx.Module):
    """Result of `bifurcation_diagram`.

    Attributes:
        critical: the `NonlinearCriticalSpeed` (Hopf speed, type, nonlinear critical speed).
        cycles: the cycle `Branch` born at the Hopf point.
        equilibrium: the equilibrium `Branch` over the window (``equilibria=True``), or None
            (a symmetric vehicle on straight track: the centred state, stable below the Hopf
            speed and unstable above it).
    """

    critical: NonlinearCriticalSpeed
    cycles: Branch
    equilibrium: Branch | None = None

    def __repr__(self) -> str:
        return f"BifurcationDiagram({self.critical!r}, cycles={self.cycles!r})"


def bifurcation_diagram(system, *, bracket, p_bounds=None, equilibria: bool = False, equilibrium_points: int = 24,
                        track=None, **kwargs) -> BifurcationDiagram:
    """The bifurcation diagram of ``system`` (a model: speed [m/s]; or a `Field`).

    Args:
        bracket: (p_lo, p_hi) holding the Hopf point.
        p_bounds: continuation window (default as `nonlinear_critical_speed`).
        equilibria: also continue the equilibrium over the window (needed where it moves
            with the parameter: a failed yaw damper, asymmetric wheels, a curve).
        **kwargs: passed to `nonlinear_critical_speed` (n_points, steps, amplitude_state,
            amplitude_limit, ...).
    """
    res = nonlinear_critical_speed(system, bracket=bracket, p_bounds=p_bounds, track=track, **kwargs)
    eq = None
    if equilibria:
        lo = float(p_bounds[0]) if p_bounds is not None else 0.2 * float(bracket[0])
        hi = float(p_bounds[1]) if p_bounds is not None else 1.5 * float(bracket[1])
        eq = equilibrium_branch(as_field(system, track=track), lo, hi, n_points=equilibrium_points,
                                amplitude_state=kwargs.get("amplitude_state", 0))
    return BifurcationDiagram(critical=res, cycles=res.branch, equilibrium=eq)
