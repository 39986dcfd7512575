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
fingerprints the run: population size, chunk size and a SHA-256 over ``fn``, ``shared``
and ``members`` -- their tree structure, static fields and options by value, arrays by
dtype, shape and content, and callables (``fn``, ``where=``, objectives) by qualified
name, code (byte code, constants, names) and closure values -- plus the optional
``run_id`` (name a run whose callables the code hash cannot tell apart, e.g. callable
objects with hidden state).  Each chunk file also stores the run fingerprint and its
chunk index.  Calling again with the same arguments loads the finished chunks and
evaluates only the missing ones, so a study interrupted after hours resumes where it
stopped.  Refused with a ``ValueError`` naming the path: a directory that holds a
different run, chunk files without ``manifest.json``, a chunk of another run or with
another index, and an unreadable (truncated, corrupt) chunk file -- delete that file
to recompute its chunk, or the directory to start over.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import sys
import time
import types
import zipfile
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


_MAX_DEPTH = 12


def _hash_code(h, code: types.CodeType, depth: int, seen: set) -> None:
    h.update(code.co_code)
    h.update(repr(code.co_names).encode())
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            _hash_code(h, c, depth + 1, seen)
        else:
            h.update(f"{type(c).__name__}:{c!r}".encode())


def _hash_obj(h, x, depth: int = 0, seen: set | None = None) -> None:
    """Canonical, process-independent hash of a pytree with its static parts: structure
    (types, field names, dict keys), arrays by content, callables by qualified name, code
    and closure values, other values by repr."""
    seen = set() if seen is None else seen
    if depth > _MAX_DEPTH:
        h.update(b"<deep>")
        return
    if x is None or isinstance(x, (bool, int, float, complex, str, bytes)):
        h.update(f"{type(x).__name__}:{x!r};".encode())
        return
    if eqx.is_array(x) or isinstance(x, (np.ndarray, np.generic)):
        a = np.ascontiguousarray(np.asarray(x))
        h.update(f"arr:{a.dtype.str}{a.shape};".encode())
        h.update(a.tobytes())
        return
    if isinstance(x, jax.ShapeDtypeStruct):
        h.update(f"sds:{x.dtype}{x.shape};".encode())
        return
    if id(x) in seen:
        h.update(b"<cycle>")
        return
    seen = seen | {id(x)}
    t = type(x)
    h.update(f"<{t.__module__}.{t.__qualname__}>".encode())
    if isinstance(x, dict):
        for k in sorted(x, key=repr):
            h.update(f"key:{k!r}".encode())
            _hash_obj(h, x[k], depth + 1, seen)
    elif isinstance(x, (list, tuple)):
        h.update(f"len:{len(x)}".encode())
        for v in x:
            _hash_obj(h, v, depth + 1, seen)
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):   # equinox Modules: every field, static too
        for f in dataclasses.fields(x):
            h.update(f"field:{f.name}".encode())
            _hash_obj(h, getattr(x, f.name, None), depth + 1, seen)
    elif isinstance(x, types.MethodType):
        _hash_obj(h, x.__func__, depth + 1, seen)
        _hash_obj(h, x.__self__, depth + 1, seen)
    elif isinstance(x, types.FunctionType):
        h.update(f"fn:{x.__module__}.{x.__qualname__}".encode())
        _hash_code(h, x.__code__, depth, seen)
        _hash_obj(h, x.__defaults__, depth + 1, seen)
        for cell in x.__closure__ or ():
            try:
                v = cell.cell_contents
            except ValueError:       # empty cell
                v = None
            _hash_obj(h, v, depth + 1, seen)
    elif hasattr(x, "func") and hasattr(x, "args") and hasattr(x, "keywords"):   # functools.partial
        _hash_obj(h, (x.func, x.args, x.keywords), depth + 1, seen)
    elif callable(x) and hasattr(x, "__wrapped__"):   # jax.jit, functools.wraps
        _hash_obj(h, x.__wrapped__, depth + 1, seen)
    elif callable(x):
        h.update(f"fn:{getattr(x, '__module__', '')}.{getattr(x, '__qualname__', t.__qualname__)}".encode())
    else:
        leaves, treedef = jax.tree.flatten(x)
        if len(leaves) == 1 and leaves[0] is x:   # an opaque leaf (its repr, without memory addresses)
            h.update(re.sub(r" at 0x[0-9a-fA-F]+", "", repr(x)).encode())
        else:
            h.update(repr(treedef).encode())
            for v in leaves:
                _hash_obj(h, v, depth + 1, seen)


def _fingerprint(*trees) -> str:
    """SHA-256 of the trees: structure and static fields, arrays by dtype, shape and bytes,
    callables by qualified name + code + closure values, other values by repr."""
    h = hashlib.sha256()
    for tree in trees:
        _hash_obj(h, tree)
    return h.hexdigest()


class _Checkpoint:
    """Finished chunks of one `population_map` run on disk (see the module docstring)."""

    def __init__(self, directory, manifest: dict, label: str):
        self.dir = Path(directory)
        self.writer = jax.process_index() == 0
        self.label = label
        self.fingerprint = manifest["fingerprint"]
        path = self.dir / "manifest.json"
        if not path.exists() and self.dir.is_dir() and any(self.dir.glob("chunk_*.npz")):
            raise ValueError(f"{label}: checkpoint directory {str(self.dir)!r} holds chunk files but no "
                             f"manifest.json, so they cannot be matched to this run; delete the directory "
                             f"(or its chunk_*.npz files) to start over")
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError) as e:
                raise ValueError(f"{label}: checkpoint manifest {str(path)!r} is unreadable ({e}); delete the "
                                 f"directory to start over") from None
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
        try:
            with np.load(path) as z:
                names = set(z.files)
                if "run_fingerprint" not in names or "chunk_index" not in names:
                    raise ValueError("no run fingerprint or chunk index stored")
                fp, idx = str(z["run_fingerprint"]), int(z["chunk_index"])
                n_arr = sum(1 for name in names if name.startswith("arr_"))
                leaves = [z[f"arr_{i}"] for i in range(n_arr)]
        except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as e:
            raise ValueError(f"{self.label}: checkpoint chunk {str(path)!r} is unreadable or incomplete ({e}); "
                             f"delete this file to recompute chunk {k}, or the directory to start over") from None
        if fp != self.fingerprint or idx != k:
            raise ValueError(f"{self.label}: checkpoint chunk {str(path)!r} belongs to "
                             f"{'another run' if fp != self.fingerprint else f'chunk {idx}'}, not chunk {k} of this "
                             f"run; delete this file to recompute it, or the directory to start over")
        return leaves

    def save(self, k: int, out):
        if self.writer:
            leaves = jax.tree.leaves(eqx.filter(out, eqx.is_array))
            self._atomic(self._path(k), lambda f: np.savez(f, *leaves, run_fingerprint=np.asarray(self.fingerprint),
                                                           chunk_index=np.asarray(k)))


def population_map(fn: Callable[[Any, Any], Any], shared: Any, members: Any, *, chunk_size: int | None = None,
                   devices: Sequence | None = None, progress: bool = False, label: str = "population_map",
                   unit: tuple[str, float] = ("member", 1.0), pad_to_chunk: bool = False,
                   checkpoint: str | os.PathLike | None = None, run_id: str | None = None) -> Any:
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
        run_id: optional name of the run, stored in the checkpoint fingerprint (for
            callables whose identity the code hash cannot see).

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
        ck = _Checkpoint(checkpoint, {"version": 2, "members": n, "chunk_size": chunk, "chunks": n_chunks,
                                      "run_id": run_id, "fingerprint": _fingerprint(fn, shared, members, run_id)},
                         label)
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
