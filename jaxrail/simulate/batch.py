"""`simulate_batch`: a population of runs, sharded across devices and chunked.

    pop = simulate_batch(model, track, speed, t_final,
                         where=lambda m: m.params.yaw_damper.damper.damping,
                         values=jnp.linspace(1e6, 5e6, 1024), chunk_size=256)

The population is the leading axis of any of: ``values`` (leaves put into ``model`` by
``where``), a stacked model (``stacked_model=True``, e.g. from `stack`), a stacked track
(``track_batched=True``, e.g. ``Track`` with a `jaxrail.track.irregularities` sample per
member), speeds (``speed_batched=True``) and initial states (``x0_batched=True``).  Unbatched
inputs are shared by every member.

Devices (through `jaxrail.parallel.population_map`): each chunk is split evenly across
``devices`` (default ``jax.devices()``, every device of every process) by `jax.shard_map`
over a 1-D mesh with axis ``"batch"``; each device runs `jax.vmap` of `simulate` on its
slice, so a device's loop finishes on its own.  With one device this is plain `vmap`.  Chunks (``chunk_size`` members, padded to a
multiple of the device count by repeating the last member) run one after the other and
are copied to host memory, so populations larger than device memory work; every chunk
has the same shape, so there is one compilation.

Several processes or hosts (`jaxrail.parallel.initialize()` on every process, the same
program and the same inputs on every process; docs/parallel.md): the chunks are shared out
among the processes, each evaluates its chunks on its own devices, and every process
returns the whole population (`jaxrail.parallel.population_map`).
"""

from __future__ import annotations

from typing import Any, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxrail.parallel import leading_size, population_map
from jaxrail.simulate.solution import Solution
from jaxrail.simulate.solve import simulate

__all__ = ["simulate_batch", "stack", "population_size"]


def stack(items: Sequence[Any]) -> Any:
    """Stack a list of pytrees of the same structure (models, tracks, speed profiles) along
    a new leading axis (array leaves only; static fields must agree)."""
    items = list(items)
    if not items:
        raise ValueError("stack: empty list")
    dyn = [eqx.partition(it, eqx.is_array) for it in items]
    st0 = dyn[0][1]
    td = jax.tree.structure(dyn[0][0])
    for d, s in dyn[1:]:
        if jax.tree.structure(d) != td or jax.tree.structure(s) != jax.tree.structure(st0):
            raise ValueError("stack: items differ in structure or static fields")
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *[d for d, _ in dyn])
    return eqx.combine(stacked, st0)


def _leading(tree, name) -> int:
    try:
        return leading_size(tree, name)
    except ValueError as e:
        raise ValueError(f"simulate_batch: {e}") from None


def population_size(batched: dict) -> int:
    """Common leading size of the batched inputs (ValueError naming the one that differs)."""
    sizes = {k: _leading(v, k) for k, v in batched.items()}
    if not sizes:
        raise ValueError("simulate_batch: nothing is batched; give values=, stacked_model=True, "
                         "track_batched=True, speed_batched=True or x0_batched=True")
    if len(set(sizes.values())) != 1:
        raise ValueError(f"simulate_batch: batched inputs have different population sizes {sizes}")
    return next(iter(sizes.values()))


def _member(shared: dict, b: dict) -> Solution:
    model = b["model"] if "model" in b else shared["model"]
    if "values" in b:
        model = eqx.tree_at(shared["where"], model, b["values"])
    track = b["track"] if "track" in b else shared["track"]
    speed = b["speed"] if "speed" in b else shared["speed"]
    x0 = b["x0"] if "x0" in b else shared["x0"]
    return simulate(model, track, speed, shared["t_final"], x0=x0, **shared["kw"])


#: Default members per CPU device and chunk of `simulate_batch` (measured, see its docstring).
CPU_MEMBERS_PER_DEVICE = 128


def simulate_batch(model, track=None, speed: Any = None, t_final: float | None = None, *, where=None,
                   values: Any = None, stacked_model: bool = False, track_batched: bool = False,
                   speed_batched: bool = False, x0: Any = None, x0_batched: bool = False,
                   chunk_size: int | None = None, pad_to_chunk: bool = False, devices: Sequence | None = None,
                   progress: bool = False, checkpoint=None, run_id: str | None = None,
                   **simulate_kwargs) -> Solution:
    """Run a population with `simulate`, sharded across devices and in chunks.

    Args:
        model: the base model (or, with ``stacked_model=True``, a model whose array leaves
            all carry the population axis, e.g. ``stack([m1, m2, ...])``).
        track, speed, t_final: as for `simulate`; ``track``/``speed`` carry the population
            axis when ``track_batched``/``speed_batched``.
        where, values: member i is ``eqx.tree_at(where, model, values[i])``; ``values`` is an
            array or a pytree of arrays (leading axis = population), ``where`` returns the
            matching node(s) of the model, e.g.
            ``lambda m: (m.params.primary.ky, m.params.yaw_damper.damper.damping)``.
            Reuse the same ``where`` object to reuse the compilation.
        x0: initial state(s) ((n_states,) shared or (B, n_states) with ``x0_batched``).
        chunk_size: members per chunk; rounded up to a multiple of the devices per process.
            Default: on CPU `CPU_MEMBERS_PER_DEVICE` (128) per device of a process,
            elsewhere the whole population (an equal share per process with several).
            Measured on 2 CPU devices (full high-speed car, 1024 members):
            61 design·sim-s/s with 128 per device against 53 with 64 and 48 unchunked
            (large per-device batches fall out of the caches).
        pad_to_chunk: pad a population smaller than ``chunk_size`` up to it (copies of the
            last member, discarded), so that calls with different population sizes (an
            optimiser's iterations, a final check of its archive) reuse one compilation.
        devices: devices to shard over (default ``jax.devices()``).
        progress: print one line per chunk (members done, elapsed, throughput) to stderr.
        checkpoint: a directory that makes the run resumable (finished chunks stored,
            only missing ones evaluated on a repeated call; `jaxrail.parallel.population_map`).
        run_id: optional name of the run, stored in the checkpoint fingerprint, so two
            studies sharing a directory never share chunks (`jaxrail.parallel.population_map`).
        **simulate_kwargs: forwarded to `simulate` (solver, dt, saveat, outputs, ...).

    Returns:
        `Solution` with a leading population axis, NumPy arrays on the host.  Each member
        has its own ``status``; a failing member never aborts the others.
    """
    if t_final is None or speed is None:
        raise ValueError("simulate_batch: speed and t_final are required")
    if (where is None) != (values is None):
        raise ValueError("simulate_batch: give both where= and values=, or neither")
    if where is not None and stacked_model:
        raise ValueError("simulate_batch: use either where/values or stacked_model=True")
    bat: dict = {}
    shared: dict = {"model": model, "track": track, "speed": speed, "x0": x0, "where": where,
                    "t_final": float(t_final), "kw": dict(simulate_kwargs)}
    if values is not None:
        bat["values"] = jax.tree.map(jnp.asarray, values)
    for name, flag in (("model", stacked_model), ("track", track_batched), ("speed", speed_batched),
                       ("x0", x0_batched)):
        if flag:
            if shared[name] is None:
                raise ValueError(f"simulate_batch: {name}_batched=True but {name} is None")
            bat[name] = shared.pop(name)
            if name == "speed" and not hasattr(bat[name], "speed"):
                bat[name] = jnp.asarray(bat[name], dtype=jnp.result_type(float))
            if name == "x0":
                bat[name] = jnp.asarray(bat[name], dtype=jnp.result_type(float))
    population_size(bat)
    if chunk_size is not None and int(chunk_size) < 1:
        raise ValueError(f"simulate_batch: chunk_size must be >= 1, got {chunk_size}")
    if chunk_size is None:
        devs = jax.devices() if devices is None else list(devices)
        if devs[0].platform == "cpu":     # per process: with several processes a chunk runs in one of them
            chunk_size = CPU_MEMBERS_PER_DEVICE * max(1, max(sum(d.process_index == p for d in devs)
                                                             for p in {d.process_index for d in devs}))
    return population_map(_member, shared, bat, chunk_size=chunk_size, devices=devices, progress=progress,
                          label="simulate_batch", unit=("member*sim-s", float(t_final)), pad_to_chunk=pad_to_chunk,
                          checkpoint=checkpoint, run_id=run_id)
