"""Named state layout of a vehicle model.

A model's state vector is ``x = [q, q_dot, internal]``:

* ``q`` — the generalised coordinates, each a (body, dof) pair, e.g.
  ``("wheelset0", "y")``, ``("frame1", "psi")``, ``("carbody", "phi")``;
* ``q_dot`` — their time derivatives, in the same order;
* ``internal`` — first-order states of force elements (e.g. the force of a
  Maxwell yaw damper, in kN) and, optionally, the forward speed.

Every state has a name ``"<body>.<dof>"`` (positions), ``"<body>.<dof>_dot"``
(velocities) or ``"<element>.<quantity>"`` (internal states).  Bodies are
named ``wheelset<i>`` (numbered from the front), ``frame<j>`` (front bogie
first) and ``carbody``; the *kind* of a body is its name without the number.

DOF names: ``y`` lateral [m] (+ left), ``z`` vertical [m] (+ up), ``phi``
roll [rad] (+ left side up), ``theta`` pitch [rad] (+ nose down, right-hand
about +y), ``psi`` yaw [rad] (+ nose to the left).
"""

from __future__ import annotations

import equinox as eqx
import numpy as np

__all__ = ["StateLayout"]


def _body_kind(body: str) -> str:
    return body.rstrip("0123456789")


class StateLayout(eqx.Module):
    """Static description of a model's state vector (no array leaves).

    Attributes:
        names: one name per state.
        bodies: the body (or element) each state belongs to.
        dofs: the DOF or quantity of each state (``"y"``, ``"psi"``, ``"force_kN"``...).
        kinds: ``"position"``, ``"velocity"`` or ``"internal"``.
        scales: a typical magnitude per state in SI (used to scale eigenvectors and
            energy shares; e.g. 1e-3 m for displacements).
    """

    names: tuple[str, ...] = eqx.field(static=True)
    bodies: tuple[str, ...] = eqx.field(static=True)
    dofs: tuple[str, ...] = eqx.field(static=True)
    kinds: tuple[str, ...] = eqx.field(static=True)

    @classmethod
    def build(cls, coordinates: list[tuple[str, str]], internal: list[tuple[str, str]] = ()) -> "StateLayout":
        """Layout from the list of (body, dof) coordinates and (element, quantity) internal states."""
        names, bodies, dofs, kinds = [], [], [], []
        for body, dof in coordinates:
            names.append(f"{body}.{dof}"); bodies.append(body); dofs.append(dof); kinds.append("position")
        for body, dof in coordinates:
            names.append(f"{body}.{dof}_dot"); bodies.append(body); dofs.append(dof); kinds.append("velocity")
        for element, quantity in internal:
            names.append(f"{element}.{quantity}"); bodies.append(element); dofs.append(quantity)
            kinds.append("internal")
        if len(set(names)) != len(names):
            raise ValueError("StateLayout: duplicate state names")
        return cls(tuple(names), tuple(bodies), tuple(dofs), tuple(kinds))

    # ------------------------------------------------------------------ sizes
    @property
    def n_states(self) -> int:
        return len(self.names)

    @property
    def n_coordinates(self) -> int:
        return self.kinds.count("position")

    @property
    def n_internal(self) -> int:
        return self.kinds.count("internal")

    # ---------------------------------------------------------------- lookups
    def index(self, name: str) -> int:
        """Index of the state called ``name`` (ValueError listing the names if absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"no state named {name!r}; states are {self.names}") from None

    def select(self, *, body: str | None = None, body_kind: str | None = None, dof: str | None = None,
               kind: str | None = None) -> np.ndarray:
        """Indices of the states matching every given filter (``body_kind`` e.g. ``"wheelset"``)."""
        out = []
        for i, (b, d, k) in enumerate(zip(self.bodies, self.dofs, self.kinds)):
            if body is not None and b != body:
                continue
            if body_kind is not None and _body_kind(b) != body_kind:
                continue
            if dof is not None and d != dof:
                continue
            if kind is not None and k != kind:
                continue
            out.append(i)
        return np.asarray(out, dtype=int)

    @property
    def body_names(self) -> tuple[str, ...]:
        """Bodies carrying coordinates, in state order (no duplicates)."""
        seen: list[str] = []
        for b, k in zip(self.bodies, self.kinds):
            if k == "position" and b not in seen:
                seen.append(b)
        return tuple(seen)

    def body_kind(self, body: str) -> str:
        """``"wheelset"``, ``"frame"``, ``"carbody"`` or the element kind of ``body``."""
        return _body_kind(body)

    def view(self, x) -> dict[str, object]:
        """Dict ``name -> x[..., i]`` (works on batched arrays with states last)."""
        return {n: x[..., i] for i, n in enumerate(self.names)}
