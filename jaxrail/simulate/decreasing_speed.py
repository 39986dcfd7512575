"""The papers' time-domain ways to the nonlinear critical speed: the decreasing-speed
(velocity-reducing) method and the initial-state excitation method (ISEM).

* **Decreasing speed** (the locomotive hunting study's "small-amplitude" speed; Polach 2006):
  start on the large hunting cycle above the critical speed, decelerate at a constant
  rate on smooth straight track, and record the wheelset amplitude against the speed;
  the speed at which it collapses below ``threshold`` is the method's critical speed.  It
  lags the fold of cycles by an amount that grows with the deceleration (the state needs
  time to leave the vanishing cycle), so it is an *upper* estimate that converges to the
  fold speed as the deceleration → 0 (measure it at two rates).
* **ISEM** (the EMU study's bifurcation diagrams): a grid of initial lateral amplitudes
  × constant speeds, each run long enough to settle; the final amplitude map gives the
  stable branches of the diagram (zero: the equilibrium; finite: the hunting cycle).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from jaxrail.simulate.batch import simulate_batch
from jaxrail.simulate.solution import SUCCESS
from jaxrail.simulate.solve import simulate

__all__ = ["DecreasingSpeedResult", "decreasing_speed_method", "ISEMResult", "isem", "window_amplitude",
           "amplitude_crossing"]


def window_amplitude(y: Array, n_window: int) -> Array:
    """Half peak-to-peak of y over consecutive windows of ``n_window`` samples (..., n_t // n_window)."""
    n = (y.shape[-1] // n_window) * n_window
    w = y[..., :n].reshape(y.shape[:-1] + (n // n_window, n_window))
    return 0.5 * (jnp.max(w, axis=-1) - jnp.min(w, axis=-1))


def amplitude_crossing(amplitude: Array, speed: Array, threshold: float) -> Array:
    """The speed where ``amplitude`` first falls below ``threshold``, linear between the
    samples (``amplitude`` (..., n_windows), ``speed`` broadcastable to it, in the order run); NaN if
    it never does or already starts below.  The decreasing-speed method's critical speed."""
    amplitude = jnp.asarray(amplitude)
    speed = jnp.broadcast_to(jnp.asarray(speed), amplitude.shape)
    below = amplitude < threshold
    i = jnp.argmax(below, axis=-1)[..., None]
    j = jnp.maximum(i - 1, 0)
    take = lambda x, k: jnp.take_along_axis(x, k, axis=-1)[..., 0]     # noqa: E731
    a0, a1, v0, v1 = take(amplitude, j), take(amplitude, i), take(speed, j), take(speed, i)
    w = jnp.clip((a0 - threshold) / jnp.where(a0 > a1, a0 - a1, 1.0), 0.0, 1.0)
    found = jnp.any(below, axis=-1) & (i[..., 0] > 0)
    return jnp.where(found, v0 + w * (v1 - v0), jnp.nan)


class DecreasingSpeedResult(eqx.Module):
    """Result of `decreasing_speed_method`.

    Attributes:
        speed: window-centre speeds [m/s] (n_windows,), decreasing.
        amplitude: max over wheelsets of the half peak-to-peak lateral displacement in each
            window [m] (n_windows,).
        critical_speed: the speed where the amplitude first falls below ``threshold`` (linear
            interpolation between windows) [m/s]; NaN if it never does or the run failed.
        deceleration: the rate used [m/s²].
        status: the run's `Solution.status` (0 success).
    """

    speed: Array
    amplitude: Array
    critical_speed: Array
    deceleration: Array
    status: Array


def decreasing_speed_method(model, v_start: float, v_end: float, *, deceleration: float, x0, window: float = 0.5,
                            threshold: float = 5e-4, track=None, **simulate_kwargs) -> DecreasingSpeedResult:
    """Decelerate from ``v_start`` to ``v_end`` [m/s] at ``deceleration`` [m/s², > 0], from ``x0``
    (a state on the hunting cycle, e.g. `PeriodicOrbit.x0` or the end of a run), and find
    where the hunting stops (module docstring).  ``simulate_kwargs`` go to `simulate`."""
    from jaxrail.track import LinearSpeed, straight

    if not (v_start > v_end > 0 and deceleration > 0):
        raise ValueError(f"decreasing_speed_method: need v_start > v_end > 0 and deceleration > 0, got "
                         f"{v_start}, {v_end}, {deceleration}")
    t_final = (v_start - v_end) / deceleration
    prof = LinearSpeed(v_start, -deceleration, 0.5 * v_end)
    nw = model.n_wheelsets
    outputs = tuple(f"wheelset{i}_y" for i in range(nw))
    kw = dict(simulate_kwargs)
    kw.setdefault("saveat", 0.005)
    sol = simulate(model, track if track is not None else straight(), prof, t_final, x0=x0, outputs=outputs,
                   save_states=False, **kw)
    y = jnp.stack([jnp.asarray(sol.outputs[o]) for o in outputs])
    dt = float(np.asarray(sol.ts[1] - sol.ts[0]))
    nwin = max(2, int(round(window / dt)))
    amp = jnp.max(window_amplitude(y, nwin), axis=0)
    tc = (jnp.arange(amp.shape[0]) + 0.5) * nwin * dt
    v = v_start - deceleration * tc
    vc = jnp.where(sol.status == SUCCESS, amplitude_crossing(amp, v, threshold), jnp.nan)
    return DecreasingSpeedResult(speed=v, amplitude=amp, critical_speed=vc,
                                 deceleration=jnp.asarray(deceleration), status=sol.status)


class ISEMResult(eqx.Module):
    """Result of `isem`: ``final_amplitude`` (n_amplitudes, n_speeds) [m], the max over
    wheelsets of the half peak-to-peak lateral displacement over the last ``tail`` seconds,
    for each initial amplitude (rows, ``amplitudes`` [m]) and speed (columns, ``speeds``
    [m/s]); ``status`` the runs' statuses (same shape)."""

    speeds: Array
    amplitudes: Array
    final_amplitude: Array
    status: Array


def isem(model, speeds, amplitudes, *, t_final: float, tail: float = 1.0, track=None, chunk_size: int | None = None,
         **simulate_kwargs) -> ISEMResult:
    """Initial-state excitation method: every wheelset displaced laterally by each of
    ``amplitudes`` [m] at t = 0, run at each of ``speeds`` [m/s] on smooth track for
    ``t_final`` seconds, as one `simulate_batch` population."""
    from jaxrail.track import straight

    speeds = np.asarray(speeds, dtype=float).ravel()
    amplitudes = np.asarray(amplitudes, dtype=float).ravel()
    if speeds.size == 0 or amplitudes.size == 0 or np.any(speeds <= 0) or t_final <= 2 * tail:
        raise ValueError("isem: need positive speeds, at least one amplitude and t_final > 2 tail")
    names = model.state_names
    idx = [names.index(f"wheelset{i}.y") for i in range(model.n_wheelsets)]
    x_eq = np.asarray(model.equilibrium_state(model.inputs(float(speeds[0]))))
    A, V = np.meshgrid(amplitudes, speeds, indexing="ij")
    x0 = np.repeat(x_eq[None], A.size, axis=0)
    x0[:, idx] += A.reshape(-1, 1)
    outputs = tuple(f"wheelset{i}_y" for i in range(model.n_wheelsets))
    kw = dict(simulate_kwargs)
    kw.setdefault("saveat", 0.005)
    sols = simulate_batch(model, track if track is not None else straight(), jnp.asarray(V.reshape(-1)), t_final,
                          speed_batched=True, x0=jnp.asarray(x0), x0_batched=True, outputs=outputs, save_states=False,
                          chunk_size=chunk_size, **kw)
    y = jnp.stack([jnp.asarray(sols.outputs[o]) for o in outputs], axis=1)       # (B, nw, n_t)
    ts = jnp.asarray(sols.ts)
    last = ts >= ts[..., -1:] - tail
    mx = jnp.max(jnp.where(last[..., None, :], y, -jnp.inf), axis=(-1, -2))
    mn = jnp.min(jnp.where(last[..., None, :], y, jnp.inf), axis=(-1, -2))
    amp = 0.5 * (mx - mn)
    st = jnp.asarray(sols.status)
    return ISEMResult(speeds=jnp.asarray(speeds), amplitudes=jnp.asarray(amplitudes),
                      final_amplitude=jnp.where(st == SUCCESS, amp, jnp.nan).reshape(A.shape),
                      status=st.reshape(A.shape))
