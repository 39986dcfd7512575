"""`simulate`: one time-domain run of a vehicle model on diffrax.

    sol = simulate(model, track, speed, t_final)            # RK4, dt = 2 ms, save every 5 ms
    sol.signal("carbody_front_ay"), sol.status

Solvers (``solver=``, or any diffrax solver instance):

* ``"rk4"`` (default): classical 4th-order Runge-Kutta with a constant step ``dt``
  (a diffrax `AbstractERK` with the classical tableau).  Fixed steps batch without
  lock-step waste under `vmap`.  The default dt = 2 ms is the largest step that keeps the
  full high-speed car on a linear table within 1 % RMS of a tight adaptive reference
  (frame ay 4.8e-3 at 300 km/h; 2.5 ms gave 1.2e-2).  On S1002/UIC60 it keeps carbody and
  band-passed (0.5-10 Hz) frame accelerations within 1 % up to 350 km/h and A_high and
  Sperling within 0.15 % up to 400 km/h, but not the unfiltered frame acceleration
  (2.0 % at 350 km/h): use dt = 1 ms for unfiltered frame accelerations or wheel/rail
  forces on real profiles, and above 350 km/h (docs/simulate.md).  2 ms is within RK4's
  stability limit (|lambda| dt <= 2.8:
  |lambda|max 270-830 1/s at 40-125 m/s, up to ~1500 1/s at 20 m/s with the S1002 table,
  ~1800-3200 1/s at 5 m/s).  Below ~25 m/s use dt = 1 ms or less, or the implicit solver;
  fixed-step RK4 beyond its limit can give bounded but wrong answers (docs/simulate.md).
* ``"tsit5"``, ``"dopri5"``, ``"dopri8"``, ``"bosh3"``, ``"heun"``: explicit; adaptive
  (PID controller, ``rtol``/``atol``) unless ``stepsize="fixed"``.
* ``"kvaerno3"``, ``"kvaerno4"``, ``"kvaerno5"``: implicit (ESDIRK, stiff creep at low
  speed), adaptive.

Every run reports a status (`jaxrail.simulate.solution.STATUS`) instead of raising
(diffrax ``throw=False``); see `Solution`.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Sequence

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail._host_free import errors_as_nan
from jaxrail.simulate.solution import INVALID_INPUT, Solution, _combine_status

__all__ = ["simulate", "RK4", "SOLVERS", "WHEEL_RAIL_FIELDS"]

_RK4_TABLEAU = dfx.ButcherTableau(
    c=np.array([0.5, 0.5, 1.0]),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    b_error=np.zeros(4),
    a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
)


class RK4(dfx.AbstractERK):
    """Classical 4th-order Runge-Kutta (4 stages, no error estimate: constant steps only).

    Dense output between steps is the cubic Hermite interpolant of the step's end values
    and stage derivatives; save on the step grid (multiples of dt) for exact values."""

    tableau: ClassVar[dfx.ButcherTableau] = _RK4_TABLEAU
    interpolation_cls: ClassVar = dfx.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        del terms
        return 4


#: solver name -> (constructor, has an error estimate)
SOLVERS = {
    "rk4": (RK4, False), "tsit5": (dfx.Tsit5, True), "dopri5": (dfx.Dopri5, True), "dopri8": (dfx.Dopri8, True),
    "bosh3": (dfx.Bosh3, True), "heun": (dfx.Heun, True), "euler": (dfx.Euler, False),
    "kvaerno3": (dfx.Kvaerno3, True), "kvaerno4": (dfx.Kvaerno4, True), "kvaerno5": (dfx.Kvaerno5, True),
}

#: WheelRailState fields added to the outputs as ``wheel{i}_{left,right}_{field}``
WHEEL_RAIL_FIELDS = ("N", "xi", "eta", "spin", "Fx", "Fy", "Mz", "contact_angle", "rail_contact")


@dataclass(frozen=True)
class _Config:
    """Static (hashable) part of a run: changing it recompiles."""

    solver: Any
    adaptive: bool
    n_save: int
    max_steps: int
    outputs: Any            # "all", "signals", None (no signals) or a tuple of names
    save_states: bool
    divergence_limit: float
    progress: bool


def _resolve_solver(solver, stepsize):
    if isinstance(solver, str):
        key = solver.lower()
        if key not in SOLVERS:
            raise ValueError(f"simulate: solver must be one of {sorted(SOLVERS)} or a diffrax solver, "
                             f"got {solver!r}")
        cls, has_err = SOLVERS[key]
        solver_obj = cls()
    elif isinstance(solver, dfx.AbstractSolver):
        solver_obj = solver
        has_err = isinstance(solver, dfx.AbstractAdaptiveSolver) and not isinstance(solver, RK4)
    else:
        raise ValueError(f"simulate: solver must be a name or a diffrax solver, got {type(solver).__name__}")
    if stepsize is None:
        adaptive = has_err
    elif stepsize in ("fixed", "adaptive"):
        adaptive = stepsize == "adaptive"
    else:
        raise ValueError(f"simulate: stepsize must be 'fixed', 'adaptive' or None, got {stepsize!r}")
    if adaptive and not has_err:
        raise ValueError(f"simulate: solver {solver!r} has no error estimate; use stepsize='fixed' "
                         "or an adaptive solver (tsit5, dopri5, kvaerno5)")
    return solver_obj, adaptive


def _concrete_float(x, name):
    try:
        return float(x)
    except (TypeError, jax.errors.ConcretizationTypeError):
        raise ValueError(f"simulate: {name} must be a concrete number (it sets array shapes), got a traced value")


def _bucket(n: int) -> int:
    """Round a step budget up to 2^k or 1.5 * 2^k so nearby t_final share one compilation."""
    n = max(int(n), 16)
    k = 2 ** math.floor(math.log2(n))
    for m in (k, 3 * k // 2, 2 * k):
        if m >= n:
            return m
    return 2 * k


def _wheel_rail_outputs(wr) -> dict[str, Array]:
    out = {}
    nw = wr.Q.shape[0]
    for f in WHEEL_RAIL_FIELDS:
        v = getattr(wr, f)
        for i in range(nw):
            for si, side in enumerate(("left", "right")):
                out[f"wheel{i}_{side}_{f}"] = v[i, si]
    return out


def _min_wheel_load(sig: dict[str, Array]) -> Array:
    qs = [v for k, v in sig.items() if k.startswith("wheel") and k.endswith("_Q")]
    return jnp.min(jnp.stack(qs)) if qs else jnp.asarray(jnp.inf)


def _prepared_kw(model):
    """``{"prepared": model.prepare()}`` for models whose rhs accepts it (parameter-only
    work done once per run instead of once per call), else ``{}``."""
    if hasattr(model, "prepare") and "prepared" in inspect.signature(model.rhs).parameters:
        return {"prepared": model.prepare()}
    return {}


def _output_fn(model, cfg: _Config, kw):
    """``(t, y) -> (outputs, min wheel load)`` at one save point: one evaluation of the model
    (`VehicleModel.outputs`) gives the signals and, for ``outputs="all"`` or wheel/rail names,
    the wheel/rail state."""
    has_signals = hasattr(model, "signals")
    both = hasattr(model, "outputs") and callable(model.outputs)

    def fn(t, y, args):
        out: dict[str, Array] = {}
        if not has_signals:
            if cfg.outputs is not None:
                raise ValueError("simulate: this model has no signals(); use outputs=None")
            return out, jnp.asarray(jnp.inf, y.dtype)
        if both:
            sig, wr = model.outputs(t, y, args, **kw)
            wheel_rail = lambda: _wheel_rail_outputs(wr)  # noqa: E731
        else:
            sig = model.signals(t, y, args, **kw)
            wheel_rail = lambda: _wheel_rail_outputs(model.wheel_rail(t, y, args, **kw))  # noqa: E731
        if cfg.outputs in ("all", "signals"):
            out.update(sig)
            if cfg.outputs == "all":
                out.update(wheel_rail())
        elif cfg.outputs is not None:
            need_wr = any(n not in sig for n in cfg.outputs)
            extra = wheel_rail() if need_wr else {}
            for n in cfg.outputs:
                if n in sig:
                    out[n] = sig[n]
                elif n in extra:
                    out[n] = extra[n]
                else:
                    raise ValueError(f"simulate: unknown output {n!r}; the model's signals are "
                                     f"{sorted(sig)} (+ wheel{{i}}_{{left,right}}_{{{','.join(WHEEL_RAIL_FIELDS)}}})")
        return out, _min_wheel_load(sig)
    return fn


def _outputs_at_save_points(model, cfg: _Config, kw, ts, ys, reached, x0, args):
    """The outputs at every save point, evaluated after the solve.

    diffrax saves only the state (the step loop then holds one copy of the model, the rhs);
    the outputs are one `lax.map` over the saved states, so the output evaluation is compiled
    once (inside the loop it was compiled twice: diffrax also traces the save function for
    the t0 == t1 case) and one wheel/rail evaluation gives signals and wheel/rail fields.
    ``jax.checkpoint`` keeps reverse mode from storing every save point's intermediates.
    Points not reached (a failed run) are evaluated at (0, x0) and reported as inf, as
    diffrax reports their states."""
    fn = jax.checkpoint(_output_fn(model, cfg, kw))
    t_safe = jnp.where(reached, ts, jnp.zeros((), ts.dtype))
    y_safe = jnp.where(reached[:, None], ys, x0)
    out, min_q = jax.lax.map(lambda ty: fn(ty[0], ty[1], args), (t_safe, y_safe))
    inf = lambda v: jnp.where(reached.reshape((-1,) + (1,) * (v.ndim - 1)), v, jnp.inf)  # noqa: E731
    return jax.tree.map(inf, out), jnp.where(reached, min_q, jnp.inf)


def _traced_model_ok(model, track=None):
    """The eager checks as a traced flag (`jaxrail._validate.traced_valid`): a batched or
    jitted design with a non-positive or non-finite mass, inertia or other strictly
    positive field, or an unconverged contact table, gets status INVALID_INPUT."""
    from jaxrail._validate import traced_valid

    ok = traced_valid(model)
    if track is not None:
        ok = ok & traced_valid(track)
    conv = getattr(getattr(model, "contact", None), "converged", None)   # any model type with a table
    if conv is not None:
        ok = ok & jnp.all(conv)
    return ok


def _solve(model, args, x0, t1, dt, rtol, atol, dtmin, save_ts, cfg: _Config, bad_input=False) -> Solution:
    """The traced core: one diffeqsolve plus the status checks (jit/vmap-safe)."""
    dtype = x0.dtype
    t1 = jnp.asarray(t1, dtype)
    ts = jnp.asarray(save_ts, dtype)
    if cfg.adaptive:
        controller = dfx.PIDController(rtol=rtol, atol=atol, pcoeff=0.2, icoeff=0.4, dtmin=dtmin,
                                       force_dtmin=False)
    else:
        controller = dfx.ConstantStepSize()
    kw = _prepared_kw(model)
    term = dfx.ODETerm(lambda t, y, a: model.rhs(t, y, a, **kw))
    # diffrax's argument checks as pure operations, so that the program has no host callback
    # and enters the persistent cache (jaxrail._host_free).  Under vmap such a check is
    # reduced over the batch, so it must never fire: traced save times that are decreasing or
    # outside [0, t1] (concrete ones were refused in `simulate`) make *this* element
    # INVALID_INPUT and are replaced by a valid grid for the solve.
    bad_input = bad_input | jnp.any(ts[1:] < ts[:-1]) | jnp.any(ts < 0) | jnp.any(ts > t1)
    ts = jnp.clip(jax.lax.cummax(ts), 0.0, t1)
    with errors_as_nan():
        sol = dfx.diffeqsolve(term, cfg.solver, jnp.zeros((), dtype), t1, jnp.asarray(dt, dtype), x0,
                              args=args, saveat=dfx.SaveAt(ts=ts), stepsize_controller=controller,
                              max_steps=cfg.max_steps, throw=False,
                              progress_meter=dfx.TextProgressMeter() if cfg.progress else dfx.NoProgressMeter())
    # diffrax fills save points after a failure with inf: judge finiteness on the points reached
    reached = jnp.isfinite(sol.ts)
    outputs, saved_q = _outputs_at_save_points(model, cfg, kw, ts, sol.ys, reached, x0, args)
    max_abs_y = jnp.max(jnp.abs(sol.ys), axis=1)
    finite = jnp.all(jnp.where(reached, jnp.isfinite(max_abs_y), True))
    finite &= jnp.all(jnp.where(reached, max_abs_y < cfg.divergence_limit, True))
    for v in outputs.values():
        finite &= jnp.all(jnp.where(reached, jnp.isfinite(v), True))
    min_q = jnp.min(jnp.where(reached & jnp.isfinite(saved_q), saved_q, jnp.inf))
    q_nan = jnp.any(reached & jnp.isnan(saved_q))
    min_q = jnp.where(q_nan, jnp.nan, min_q)  # a NaN run: NaN, not +inf
    finite &= ~q_nan
    status = _combine_status(sol.result, finite, min_q)
    status = jnp.where(bad_input, INVALID_INPUT, status).astype(jnp.int32)
    names = tuple(model.state_names) if hasattr(model, "state_names") else ()
    return Solution(ts=ts, ys=sol.ys if cfg.save_states else None, outputs=outputs, status=status,
                    num_steps=jnp.asarray(sol.stats["num_accepted_steps"], jnp.int32), min_wheel_load=min_q,
                    state_names=names)


_solve_jit = eqx.filter_jit(_solve)


def simulate(model, track=None, speed: Any = None, t_final: float = None, *, x0: ArrayLike | None = None,
             s0: ArrayLike = 0.0, solver: str | dfx.AbstractSolver = "rk4", dt: float = 2e-3,
             stepsize: str | None = None, rtol: float = 1e-6, atol: float = 1e-8, dtmin: float = 1e-9,
             saveat: float | ArrayLike | None = 0.005, outputs: str | Sequence[str] | None = "signals",
             save_states: bool = True, max_steps: int | None = None, divergence_limit: float = 1e3,
             progress: bool = False) -> Solution:
    """Integrate ``model.rhs`` from t = 0 to ``t_final`` on ``track`` at ``speed``.

    Args:
        model: a `jaxrail.VehicleModel` (or any model with ``rhs``, ``inputs``,
            ``equilibrium_state``, ``signals``, ``wheel_rail``, ``state_names``).
        track: ``None`` (ideal straight track) or a `jaxrail.track.Track`.
        speed: forward speed [m/s] (scalar, may be traced under vmap) or a speed profile
            (`jaxrail.track.ConstantSpeed`, `LinearSpeed`).
        t_final: end time [s] (concrete: it sets the step budget and the save grid).
        x0: initial state (default ``model.equilibrium_state(args)``).
        s0: distance [m] of the carbody centre along the track at t = 0.
        solver: name (``"rk4"`` default, ``"tsit5"``, ``"dopri5"``, ``"kvaerno5"``, ...) or a
            diffrax solver instance.
        dt: constant step [s] (fixed-step) or initial step (adaptive).  Default 2 ms (see
            above: accuracy and stability limits; use <= 1 ms below ~25 m/s, above
            350 km/h and for unfiltered frame accelerations on real profiles).
        stepsize: ``"fixed"``, ``"adaptive"`` or None (fixed for rk4/euler, adaptive for the
            others).
        rtol, atol: PID-controller tolerances (adaptive); states are SI (m, rad, m/s) and
            damper forces in kN.
        dtmin: smallest adaptive step [s]; below it the run stops with status 2.
        saveat: save interval [s] (default 5 ms; between steps the cubic Hermite dense output,
            measured as accurate as on-grid saving at dt = 2 ms) or a 1-D
            array of save times in [0, t_final].  An interval's grid is padded inside the
            compiled program to 2^k or 1.5 2^k points (repeats of t_final, cut off in the
            result), so runs whose durations fall in one bucket share a compilation.
        outputs: ``"signals"`` (default: every `VehicleModel.signals` entry), ``"all"``
            (the signals plus ``wheel{i}_{left,right}_{N,xi,eta,spin,Fx,Fy,Mz,contact_angle,
            rail_contact}``: creepages, creep forces, normal loads), a sequence of names, or
            None (no signals; the wheel loads are still checked for lift-off).
        save_states: keep the full state at the save points in ``Solution.ys``.
        max_steps: step budget (default t_final/dt + 1 for fixed steps, 20 t_final/dt for
            adaptive ones), rounded up to a power of two so nearby t_final share a compilation.
        divergence_limit: any |state| above this (SI; kN for damper forces) counts as a
            blow-up (status 3).
        progress: diffrax text progress meter (single runs).

    Returns:
        `Solution` with ``ts``, ``ys``, ``outputs`` (`Solution.signal`), ``status``,
        ``num_steps``, ``min_wheel_load``.  jit- and vmap-safe in every array argument
        (model leaves, track leaves, speed, x0, s0).
    """
    if model is None or not hasattr(model, "rhs"):
        raise TypeError(f"simulate: model must have an rhs method, got {type(model).__name__}")
    if speed is None:
        raise ValueError("simulate: speed is required (m/s, or a speed profile)")
    if t_final is None:
        raise ValueError("simulate: t_final is required [s]")
    tf = _concrete_float(t_final, "t_final")
    if not (math.isfinite(tf) and tf > 0):
        raise ValueError(f"simulate: t_final must be > 0 s, got {tf}")
    dt_f = _concrete_float(dt, "dt")
    if not (math.isfinite(dt_f) and dt_f > 0):
        raise ValueError(f"simulate: dt must be > 0 s, got {dt_f}")
    for name, v in (("rtol", rtol), ("atol", atol), ("dtmin", dtmin), ("divergence_limit", divergence_limit)):
        if not (isinstance(v, (int, float)) and v > 0):
            raise ValueError(f"simulate: {name} must be a positive number, got {v!r}")
    solver_obj, adaptive = _resolve_solver(solver, stepsize)
    if not hasattr(speed, "speed"):
        try:
            v = np.asarray(speed, dtype=float)
        except (TypeError, jax.errors.TracerArrayConversionError):
            v = None
        if v is not None and (v.ndim != 0 or not np.isfinite(v) or v <= 0):
            raise ValueError(f"simulate: speed must be a finite scalar > 0 m/s (or a speed profile), got {speed!r}")
        sp = jnp.asarray(speed)
        # the same check on a traced (batched) speed becomes status INVALID_INPUT
        bad_input = ~(jnp.isfinite(sp) & (sp > 0)) if v is None else jnp.asarray(False)
    else:
        from jaxrail._validate import traced_valid, validate
        validate(speed)            # a speed profile changed by eqx.tree_at: the constructor's checks
        bad_input = ~traced_valid(speed)       # ... and on traced (batched) leaves, INVALID_INPUT
    save_ts = None
    if saveat is None:
        saveat = 0.005
    if np.ndim(saveat) == 0 and not isinstance(saveat, jax.Array):
        interval = float(saveat)
        if not interval > 0:
            raise ValueError(f"simulate: saveat interval must be > 0 s, got {interval}")
        n_save = int(round(tf / interval)) + 1
        # the grid padded with repeats of t_final to 2^k or 1.5 2^k points, as the step budget
        # is, so runs of nearby durations share one compilation (at most 50 % more output
        # evaluations, a few % of the run); the padding is cut off below
        n_keep, n_save = n_save, _bucket(n_save)
        save_ts = np.concatenate([tf * np.linspace(0.0, 1.0, n_keep), np.full(n_save - n_keep, tf)])
    else:
        if np.ndim(saveat) != 1 or np.shape(saveat)[0] < 1:
            raise ValueError("simulate: saveat must be an interval [s] or a 1-D array of save times")
        try:
            arr = np.asarray(saveat, float)
            if np.any(arr < 0) or np.any(arr > tf * (1 + 1e-12)) or np.any(np.diff(arr) < 0):
                raise ValueError("simulate: saveat times must be non-decreasing and within [0, t_final]")
        except jax.errors.TracerArrayConversionError:
            pass
        save_ts = saveat
        n_save = n_keep = int(np.shape(saveat)[0])
    if isinstance(outputs, str):
        if outputs not in ("all", "signals"):
            outputs = (outputs,)
    elif outputs is not None:
        outputs = tuple(outputs)
    if max_steps is None:
        n_fixed = int(math.ceil(tf / dt_f * (1 + 1e-9))) + 1
        # a bound only (the loop stops at t_final): the next power of two, so that most nearby
        # durations share a compilation
        max_steps = 2 ** math.ceil(math.log2(max(20 * n_fixed if adaptive else n_fixed, 16)))
    elif not (isinstance(max_steps, int) and max_steps > 0):
        raise ValueError(f"simulate: max_steps must be a positive int, got {max_steps!r}")
    if hasattr(model, "validate"):
        model.validate()     # concrete parameters and tables, as checked by the constructors
    else:
        from jaxrail._validate import validate
        validate(model)
    bad_input = bad_input | ~_traced_model_ok(model, track)
    if "s0" in inspect.signature(model.inputs).parameters:
        args = model.inputs(speed, track, s0)
    else:
        args = model.inputs(speed, track)
    if x0 is None:
        x0 = model.equilibrium_state(args)
    x0 = jnp.asarray(x0, dtype=jnp.result_type(float))
    if x0.shape != (model.n_states,):
        raise ValueError(f"simulate: x0 must have shape ({model.n_states},), got {x0.shape}")
    cfg = _Config(solver=solver_obj, adaptive=adaptive, n_save=n_save, max_steps=max_steps, outputs=outputs,
                  save_states=bool(save_states), divergence_limit=float(divergence_limit),
                  progress=bool(progress))
    f = jnp.result_type(float)
    sol = _solve_jit(model, args, x0, jnp.asarray(tf, f), jnp.asarray(dt_f, f), jnp.asarray(rtol, f),
                     jnp.asarray(atol, f), jnp.asarray(dtmin, f), save_ts, cfg, bad_input)
    if n_keep == n_save:
        return sol
    cut = lambda a: None if a is None else a[:n_keep]  # noqa: E731
    return eqx.tree_at(lambda s_: (s_.ts, s_.ys, s_.outputs), sol,
                       (cut(sol.ts), cut(sol.ys), {k: cut(v) for k, v in sol.outputs.items()}),
                       is_leaf=lambda a: a is None)
