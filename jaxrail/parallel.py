"""`population_map`: evaluate a function over a population, sharded across devices and in
chunks — the engine under `jaxrail.simulate_batch` and
`jaxrail.stability.critical_speed_batch`, usable for any per-design study.

    out = population_map(lambda shared, member: f(shared, member), shared, members,
                         chunk_size=256)

``members`` is any pytree whose array leaves share a leading population axis; ``shared``
any pytree that every member sees.  Each chunk of ``chunk_size`` members (padded to a
multiple of the device count by repeating the last member) is split evenly across
``devices`` (default ``jax.devices()``, every device of every process) by `jax.shard_map`
over a 1-D mesh with axis ``"batch"``; each device runs `jax.vmap` of ``fn`` on its
slice.  With one device this is plain `jax.vmap`.  Chunks run one after the other and are
copied to host memory (NumPy), so populations larger than device memory work; every chunk
has the same shape, so ``fn`` compiles once (reuse the same ``fn`` object across calls to
reuse the compilation).

CPU: XLA runs one program per device on its own thread, so on an n-core machine
``XLA_FLAGS=--xla_force_host_platform_device_count=n`` (set before JAX is imported) makes
the population use every core for the work that XLA:CPU runs single-threaded (LAPACK
calls, `while_loop` bodies).  Measured on the 2-core machine: critical speeds of the
high-speed car 1.4–1.7× faster on 2 CPU devices than on 1.

Multi-host (``jax.distributed.initialize()`` on every process, the same program and the
same inputs on every process): the mesh spans ``jax.devices()`` of all hosts, chunk
inputs are built with ``jax.make_array_from_callback`` and results gathered with
``multihost_utils.process_allgather``, so every process returns the whole population.

Resumable runs: ``checkpoint=directory`` writes every finished chunk to
``directory/chunk_00000.npz`` … (atomically; process 0 only) beside a manifest that
fingerprints the run (population size, chunk size, a SHA-256 of the shared and member
leaves: arrays by content, options by value, functions by name).  Calling again with the same arguments loads the finished chunks and evaluates
only the missing ones, so a study interrupted after hours resumes where it stopped; a
directory that holds a different run is refused with an error.  The function itself is
not fingerprinted: use one directory per study.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import equinox as eqx
import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

__all__ = ["population_map", "leading_size"]


def leading_size(tree, name: str = "members") -> int:
    """The common leading (population) size of the array leaves of ``tree`` (ValueError
    naming ``name`` when a leaf is a scalar or the sizes differ)."""
    leaves = jax.tree.leaves(eqx.filter(tree, eqx.is_array))
    if not leaves:
        raise ValueError(f"{name} has no array leaves to carry a population axis")
    sizes = {int(np.shape(x)[0]) for x in leaves if np.ndim(x) > 0}
    if any(np.ndim(x) == 0 for x in leaves) or len(sizes) != 1:
        raise ValueError(f"every array leaf of {name} needs the same leading population axis, "
                         f"got leading sizes {sorted(sizes)}")
    return sizes.pop()


@eqx.filter_jit
def _run_vmap(fn, shared, members):
    return jax.vmap(lambda m: fn(shared, m))(members)


_RUNNERS: dict = {}


def _runner_for(devices) -> Callable:
    key = tuple(d.id for d in devices)
    if key not in _RUNNERS:
        mesh = Mesh(np.asarray(devices), ("batch",))

        @eqx.filter_jit
        def run(fn, shared, members):
            dyn_s, st_s = eqx.partition(shared, eqx.is_array)
            dyn_m, st_m = eqx.partition(members, eqx.is_array)

            def body(ds, dm):
                s = eqx.combine(ds, st_s)
                return jax.vmap(lambda x: fn(s, eqx.combine(x, st_m)))(dm)

            f = jax.shard_map(body, mesh=mesh, in_specs=(P(), P("batch")), out_specs=P("batch"), check_vma=False)
            return f(dyn_s, dyn_m)

        _RUNNERS[key] = (mesh, run)
    return _RUNNERS[key]


def _slice(tree, start: int, stop: int, pad_to: int):
    def cut(x):
        x = np.asarray(x)[start:stop]
        n = x.shape[0]
        if n < pad_to:
            x = np.concatenate([x, np.repeat(x[-1:], pad_to - n, axis=0)], axis=0)
        return x
    dyn, st = eqx.partition(tree, eqx.is_array)
    return eqx.combine(jax.tree.map(cut, dyn), st)


def _to_global(tree, mesh: Mesh, spec):
    sharding = NamedSharding(mesh, spec)
    dyn, st = eqx.partition(tree, eqx.is_array)
    if jax.process_count() > 1:
        put = lambda x: jax.make_array_from_callback(np.shape(x), sharding, lambda idx: np.asarray(x)[idx])  # noqa
    else:
        put = lambda x: jax.device_put(x, sharding)  # noqa
    return eqx.combine(jax.tree.map(put, dyn), st)


def _to_host(tree):
    dyn, st = eqx.partition(tree, eqx.is_array)
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        dyn = multihost_utils.process_allgather(dyn, tiled=True)
    return eqx.combine(jax.tree.map(np.asarray, dyn), st)


def _fingerprint(*trees) -> str:
    """SHA-256 of the leaves: arrays by dtype, shape and bytes; functions by qualified name;
    other leaves (numbers, strings, None-free options) by repr."""
    h = hashlib.sha256()
    for tree in trees:
        for x in jax.tree.leaves(tree):
            if eqx.is_array(x):
                a = np.ascontiguousarray(np.asarray(x))
                h.update(f"{a.dtype.str}{a.shape}".encode())
                h.update(a.tobytes())
            elif callable(x):
                h.update(f"fn:{getattr(x, '__module__', '')}.{getattr(x, '__qualname__', type(x).__name__)}".encode())
            else:
                h.update(f"{type(x).__name__}:{x!r}".encode())
    return h.hexdigest()


class _Checkpoint:
    """Finished chunks of one `population_map` run on disk (see the module docstring)."""

    def __init__(self, directory, manifest: dict, label: str):
        self.dir = Path(directory)
        self.writer = jax.process_index() == 0
        path = self.dir / "manifest.json"
        if path.exists():
            old = json.loads(path.read_text())
            if old != manifest:
                diff = {k: (old.get(k), v) for k, v in manifest.items() if old.get(k) != v}
                raise ValueError(f"{label}: checkpoint directory {str(self.dir)!r} holds a different run "
                                 f"(stored vs now: {diff}); use a new directory or delete this one")
        elif self.writer:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._atomic(path, lambda f: f.write(json.dumps(manifest, indent=1).encode()))

    def _path(self, k: int) -> Path:
        return self.dir / f"chunk_{k:05d}.npz"

    def _atomic(self, path: Path, write):
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, path)

    def load(self, k: int):
        path = self._path(k)
        if not path.exists():
            return None
        with np.load(path) as z:
            return [z[f"arr_{i}"] for i in range(len(z.files))]

    def save(self, k: int, out):
        if self.writer:
            leaves = jax.tree.leaves(eqx.filter(out, eqx.is_array))
            self._atomic(self._path(k), lambda f: np.savez(f, *leaves))


def population_map(fn: Callable[[Any, Any], Any], shared: Any, members: Any, *, chunk_size: int | None = None,
                   devices: Sequence | None = None, progress: bool = False, label: str = "population_map",
                   unit: tuple[str, float] = ("member", 1.0), pad_to_chunk: bool = False,
                   checkpoint: str | os.PathLike | None = None) -> Any:
    """``fn(shared, member)`` for every member, sharded across ``devices`` and in chunks.

    Args:
        fn: pure function of (shared pytree, one member's pytree) → pytree; must be
            `jax.vmap`-safe.  A member that fails should say so in its output (a status
            field), never raise.
        shared: pytree seen by every member (arrays are replicated).
        members: pytree whose array leaves carry the population axis (size B).
        chunk_size: members per chunk (default: all of them); rounded up to a multiple of
            the device count.  A population smaller than ``chunk_size`` runs as one chunk
            of its own size (a new shape compiles again) unless ``pad_to_chunk``.
        devices: devices to shard over (default ``jax.devices()``).
        progress: print one line per chunk to stderr (members done, elapsed, rate).
        label, unit: for the progress line; ``unit = (name, weight)`` reports
            ``weight × members`` per second (e.g. ``("member*sim-s", t_final)``).
        pad_to_chunk: pad a smaller population up to ``chunk_size`` (copies of its last
            member, discarded), so that calls with any population size reuse one
            compilation (e.g. an optimiser's generations, then a sensitivity study's
            d·N + 1 designs).
        checkpoint: a directory: finished chunks are stored there and a repeated call
            with the same shared/members/chunk size evaluates only the missing chunks
            (resumable studies; see the module docstring).

    Returns:
        ``fn``'s output with a leading axis B, as NumPy arrays on the host.
    """
    n = leading_size(members)
    devices = list(jax.devices() if devices is None else devices)
    n_dev = len(devices)
    chunk = n if chunk_size is None else int(chunk_size)
    if chunk < 1:
        raise ValueError(f"{label}: chunk_size must be >= 1, got {chunk_size}")
    chunk = -(-(chunk if pad_to_chunk else min(chunk, n)) // n_dev) * n_dev
    n_chunks = -(-n // chunk)
    ck = None
    if checkpoint is not None:
        ck = _Checkpoint(checkpoint, {"version": 1, "members": n, "chunk_size": chunk, "chunks": n_chunks,
                                      "fingerprint": _fingerprint(shared, members)}, label)
    template = None
    results = []
    t_start = time.perf_counter()
    for k in range(n_chunks):
        lo, hi = k * chunk, min((k + 1) * chunk, n)
        part = _slice(members, lo, hi, chunk)
        stored = None if ck is None else ck.load(k)
        if stored is not None:
            if template is None:       # the output's structure (static parts included), by tracing only
                shape = eqx.filter_eval_shape(lambda m: jax.vmap(lambda x: fn(shared, x))(m), part)
                is_leaf = lambda x: isinstance(x, jax.ShapeDtypeStruct)  # noqa: E731
                dyn_t, st_t = eqx.partition(shape, is_leaf)
                template = (jax.tree.structure(dyn_t), st_t)
            results.append(eqx.combine(jax.tree.unflatten(template[0], stored), template[1]))
            if progress:
                print(f"{label}: chunk {k + 1}/{n_chunks} loaded from {str(checkpoint)!r}", file=sys.stderr,
                      flush=True)
            continue
        if n_dev == 1:
            out = _run_vmap(fn, shared, jax.device_put(part, devices[0]))
        else:
            mesh, run = _runner_for(devices)
            out = run(fn, _to_global(shared, mesh, P()), _to_global(part, mesh, P("batch")))
        out = _to_host(out)
        results.append(jax.tree.map(lambda x, m=hi - lo: x[:m], out))
        if ck is not None:
            ck.save(k, results[-1])
        if progress:
            el = time.perf_counter() - t_start
            print(f"{label}: chunk {k + 1}/{n_chunks}, {hi}/{n} members, {el:.1f} s, "
                  f"{hi * unit[1] / el:.1f} {unit[0]}/s", file=sys.stderr, flush=True)
    if len(results) == 1:
        return results[0]
    return jax.tree.map(lambda *xs: np.concatenate(xs, axis=0), *results)
