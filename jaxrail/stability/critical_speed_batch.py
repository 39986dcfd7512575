"""`critical_speed_batch`: the critical speed of a population of designs, sharded across
devices and in chunks (`jaxrail.parallel.population_map`).

    vc = critical_speed_batch(model, where=lambda m: m.params.yaw_damper.damper.damping,
                              values=jnp.linspace(1e6, 5e6, 1000), bracket=(20, 300),
                              states="lateral", chunk_size=200)
    vc.speed, vc.status          # NumPy arrays with a leading axis of 1000

On an n-core CPU machine start Python with
``XLA_FLAGS=--xla_force_host_platform_device_count=n`` to use every core (the LAPACK
calls and Newton loops of `critical_speed` run single-threaded per device); measured on
the 2-core machine: 1.4–1.7× the single-device throughput (benchmarks/bench_stability.py).

Several processes or hosts (`jaxrail.parallel.initialize()` first, the same program on
every process): the chunks are shared out among the processes and every process returns
the whole population (`jaxrail.parallel.population_map`, docs/parallel.md); keep
``chunk_size`` small enough that every process gets chunks.
"""

from __future__ import annotations

from typing import Any, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxrail.parallel import leading_size, population_map
from jaxrail.stability._common import check_model
from jaxrail.stability.linearize import state_indices
from jaxrail.stability.critical_speed import CriticalSpeed, critical_speed
from jaxrail.stability.sparsity import jacobian_sparsity

__all__ = ["critical_speed_batch"]


def _member(shared, member) -> CriticalSpeed:
    model = member["model"] if "model" in member else shared["model"]
    if "values" in member:
        model = eqx.tree_at(shared["where"], model, member["values"])
    return critical_speed(model, **dict(shared["kw"]))


def critical_speed_batch(model, *, where=None, values: Any = None, stacked_model: bool = False,
                         chunk_size: int | None = 200, pad_to_chunk: bool = False, devices: Sequence | None = None,
                         progress: bool = False, checkpoint=None, run_id: str | None = None,
                         **critical_speed_kwargs) -> CriticalSpeed:
    """`critical_speed` for every member of a population (each with its own status).

    Args:
        model: the base model, or with ``stacked_model=True`` a model whose array leaves all
            carry the population axis (e.g. `jaxrail.simulate.stack` of models).
        where, values: member i is ``eqx.tree_at(where, model, values[i])`` (``values``: an
            array or pytree of arrays with the population as leading axis).  Reuse the same
            ``where`` object to reuse the compilation.
        chunk_size: members per chunk (default 200; rounded up to a multiple of the devices
            per process).  Smaller chunks bound memory; larger ones amortise the dispatch.
        pad_to_chunk: pad a smaller population up to ``chunk_size`` (one compilation for
            populations of any size; `jaxrail.parallel.population_map`).
        devices: devices to shard over (default ``jax.devices()``).
        progress: one line per chunk on stderr.
        checkpoint: a directory that makes the run resumable (finished chunks stored,
            only missing ones evaluated on a repeated call; `jaxrail.parallel.population_map`).
        run_id: optional name of the run, stored in the checkpoint fingerprint, so two
            studies sharing a directory never share chunks (`jaxrail.parallel.population_map`).
        **critical_speed_kwargs: forwarded to `critical_speed` (threshold, bracket, n_sweep,
            states, ...).  ``sparsity`` defaults to ``"auto"``: `jacobian_sparsity` of the
            base model, its random rescalings and the first and last members (one
            compiled linearisation, ~1 s); ``None`` disables the compressed fit.

    Returns:
        `CriticalSpeed` with a leading population axis (NumPy arrays on the host).
    """
    if (where is None) != (values is None):
        raise ValueError("critical_speed_batch: give both where= and values=, or neither")
    if (values is None) == (not stacked_model):
        raise ValueError("critical_speed_batch: give where=/values= or stacked_model=True (exactly one)")
    kw = dict(critical_speed_kwargs)
    probe = model
    members: dict = {}
    if stacked_model:
        leading_size(model, "model")
        members["model"] = model
        probe = jax.tree.map(lambda x: x[0] if eqx.is_array(x) else x, model)
    else:
        members["values"] = jax.tree.map(jnp.asarray, values)
        leading_size(members["values"], "values")
    check_model(probe)
    if "states" in kw and kw["states"] is not None:
        kw["states"] = tuple(int(i) for i in state_indices(probe, kw["states"]))
    for key in ("bracket",):
        if key in kw:
            kw[key] = tuple(float(b) for b in kw[key])
    if "x_eq" in kw and kw["x_eq"] is not None and not isinstance(kw["x_eq"], str):
        raise ValueError("critical_speed_batch: x_eq must be None or a string; batch an array x_eq "
                         "through the model instead")
    if kw.get("sparsity", "auto") == "auto":
        kw["sparsity"] = None
        if kw.get("linearization", "fit-velocity") != "exact":
            take = lambda i: jax.tree.map(lambda x: x[i] if eqx.is_array(x) else x,  # noqa: E731
                                          members["model"] if stacked_model else members["values"])
            if stacked_model:   # the probe is member 0 already
                ends = [take(-1)]
            else:
                ends = [eqx.tree_at(where, model, take(i)) for i in (0, -1)]
            kw["sparsity"] = jacobian_sparsity(probe, states=kw.get("states"), extra_models=ends)
    shared = {"model": None if stacked_model else model, "where": where, "kw": tuple(sorted(kw.items()))}
    if any(isinstance(v, (np.ndarray, jax.Array)) for _, v in shared["kw"]):
        raise ValueError("critical_speed_batch: keyword arguments must be static (numbers, strings, tuples)")
    return population_map(_member, shared, members, chunk_size=chunk_size, devices=devices, progress=progress,
                          label="critical_speed_batch", unit=("critical speeds", 1.0), pad_to_chunk=pad_to_chunk,
                          checkpoint=checkpoint, run_id=run_id)
