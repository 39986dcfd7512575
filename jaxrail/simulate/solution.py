"""`Solution`: the result of `jaxrail.simulate` (one run, or a batch with a leading axis)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import jax
import numpy as np
from jaxtyping import Array

__all__ = ["Solution", "STATUS", "SUCCESS", "MAX_STEPS", "STEP_SIZE_COLLAPSE", "NONFINITE", "CONTACT_LOST",
           "SOLVER_FAILURE", "INVALID_INPUT", "status_message"]

#: the run reached t_final; every check passed
SUCCESS = 0
#: the solver needed more than ``max_steps`` steps (adaptive solvers)
MAX_STEPS = 1
#: the adaptive step size fell below ``dtmin`` (stiffness, or a non-finite right-hand side)
STEP_SIZE_COLLAPSE = 2
#: a state or a saved signal became non-finite or exceeded ``divergence_limit`` (blow-up)
NONFINITE = 3
#: the run finished, but a wheel lifted off (vertical load Q < 0 at a saved point)
CONTACT_LOST = 4
#: any other diffrax failure (e.g. the implicit solver's Newton iteration diverged)
SOLVER_FAILURE = 5
#: an input the eager call refuses reached a batched or traced call (e.g. a speed that is
#: not finite and > 0 under vmap); the run's numbers mean nothing
INVALID_INPUT = 6

STATUS = {SUCCESS: "success", MAX_STEPS: "max steps reached", STEP_SIZE_COLLAPSE: "step-size collapse",
          NONFINITE: "non-finite or diverged state", CONTACT_LOST: "contact lost (wheel lift-off)",
          SOLVER_FAILURE: "solver failure", INVALID_INPUT: "invalid input (speed not finite and > 0, a "
          "non-positive or non-finite mass, inertia or other strictly positive parameter, or an "
          "unconverged contact table in a batched/traced call)"}


def status_message(status) -> np.ndarray | str:
    """Human-readable message(s) for status code(s) (array in, array of str out)."""
    s = np.asarray(status)
    if s.ndim == 0:
        return STATUS.get(int(s), f"unknown status {int(s)}")
    return np.vectorize(lambda c: STATUS.get(int(c), f"unknown status {int(c)}"))(s)


class Solution(eqx.Module):
    """Result of a time-domain run (SI units).

    A batch (from ``jax.vmap(simulate)`` or `jaxrail.simulate_batch`) has the same fields
    with a leading population axis on every array.

    Attributes:
        ts: save times [s], shape (n_save,).
        ys: states at ``ts``, shape (n_save, n_states) (layout: ``state_names``), or None
            when the run was made with ``save_states=False``.
        outputs: named signals at ``ts`` (see `signal`), each of shape (n_save,).
        status: int32 code (`STATUS`): 0 success, 1 max steps, 2 step-size collapse,
            3 non-finite/diverged state, 4 contact lost, 5 other solver failure, 6 invalid
            input in a batched/traced call (what an eager call refuses).  Failures never
            abort the other members of a batch.
        num_steps: accepted solver steps.
        min_wheel_load: smallest vertical wheel load Q [N] over the saved points and all
            wheels (negative: lift-off; Q before the model's softplus floor); NaN when a
            reached point's Q is not finite.
        state_names: names of the state components (static).
    """

    ts: Array
    ys: Array | None
    outputs: dict[str, Array]
    status: Array
    num_steps: Array
    min_wheel_load: Array
    state_names: tuple[str, ...] = eqx.field(static=True, default=())

    def signal(self, name: str) -> Array:
        """The signal ``name`` at ``ts`` (e.g. ``"carbody_front_ay"`` [m/s^2],
        ``"wheel0_left_Q"`` [N], ``"wheelset0_y"`` [m]); a state by its name also works
        (e.g. ``"wheelset0.y"``) when states were saved."""
        if name in self.outputs:
            return self.outputs[name]
        if self.ys is not None and name in self.state_names:
            return self.ys[..., self.state_names.index(name)]
        raise KeyError(f"Solution.signal: no signal {name!r}; available: {sorted(self.outputs)}"
                       + (" and the states in state_names" if self.ys is not None else ""))

    def state(self, name: str) -> Array:
        """The state component ``name`` (see ``state_names``) at ``ts``."""
        if self.ys is None:
            raise ValueError("Solution.state: the run was made with save_states=False")
        return self.ys[..., self.state_names.index(name)]

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the saved signals."""
        return tuple(self.outputs)

    @property
    def dt(self) -> Array:
        """Save interval [s] (uniform save grids)."""
        return self.ts[..., 1] - self.ts[..., 0]

    @property
    def ok(self) -> Array:
        """True where the run succeeded (status 0)."""
        return self.status == SUCCESS

    @property
    def contact_lost(self) -> Array:
        """True where a wheel lifted off (min Q < 0), whatever the status."""
        return self.min_wheel_load < 0

    @property
    def message(self):
        """`status` as text (array of str for a batch)."""
        return status_message(self.status)

    def __repr__(self) -> str:
        """Status, steps, time span, sizes and the smallest wheel load, with their values."""
        from jaxrail._repr import concrete, fmt

        status = concrete(self.status)
        msg = fmt(self.message, "s") if status is not None else fmt(self.status)
        ts = concrete(self.ts)
        span = (f"t = {ts[..., 0].min():.4g} … {ts[..., -1].max():.4g} s ({ts.shape[-1]} saves)"
                if ts is not None and ts.size else f"ts {getattr(self.ts, 'shape', ())}")
        batch = f"{np.shape(status)[0]} runs, " if status is not None and np.ndim(status) else ""
        return (f"Solution({batch}status={fmt(self.status, 'd')} ({msg}), steps={fmt(self.num_steps, 'd')}, {span}, "
                f"{len(self.state_names)} states, {len(self.outputs)} signals, "
                f"min wheel load={fmt(np.asarray(self.min_wheel_load) / 1e3 if concrete(self.min_wheel_load) is not None else self.min_wheel_load, '.2f', 'kN')})")

    def member(self, i: int) -> "Solution":
        """Run ``i`` of a batched Solution (from `simulate_batch` or ``vmap(simulate)``,
        every array with the population axis first)."""
        if np.ndim(self.status) == 0:
            raise ValueError("Solution.member: this Solution is a single run, not a batch")
        return jax.tree.map(lambda a: a[i], self)

    def to_numpy(self) -> dict[str, np.ndarray]:
        """Plain NumPy dict (ts, ys, status, num_steps, min_wheel_load, every signal) for
        ``np.savez``."""
        out = {"ts": np.asarray(self.ts), "status": np.asarray(self.status),
               "num_steps": np.asarray(self.num_steps), "min_wheel_load": np.asarray(self.min_wheel_load)}
        if self.ys is not None:
            out["ys"] = np.asarray(self.ys)
            out["state_names"] = np.asarray(self.state_names)
        out.update({k: np.asarray(v) for k, v in self.outputs.items()})
        return out


def _combine_status(result_code: Array, finite: Array, min_q: Array) -> Array:
    """Status from the diffrax result, the finiteness check and the minimum wheel load."""
    import diffrax as dfx

    R = dfx.RESULTS
    solver = jnp.where(result_code == R.successful, SUCCESS,
                       jnp.where(result_code == R.max_steps_reached, MAX_STEPS,
                                 jnp.where(result_code == R.dt_min_reached, STEP_SIZE_COLLAPSE, SOLVER_FAILURE)))
    status = jnp.where(~finite, NONFINITE, solver)
    status = jnp.where((status == SUCCESS) & (min_q < 0), CONTACT_LOST, status)
    return status.astype(jnp.int32)
