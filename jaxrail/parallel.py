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

Several processes (``jaxrail.parallel.initialize()`` or ``jax.distributed.initialize()``
on every process, the same program and the same inputs on every process; see
docs/parallel.md): the chunks are shared out among the processes, round robin over the
chunks still to evaluate, and each process evaluates its chunks on its own devices (the
members of ``devices`` it holds).  A chunk never spans processes, so nothing crosses the
network while chunks run and a slow chunk holds up no other process (a chunk split across
hosts would wait, chunk by chunk, for its slowest host and gather every chunk); and a
chunk file is written whole by the process that evaluated it.  At the end every process
receives the chunks it does not hold (one ``multihost_utils.process_allgather``), so every
process returns the whole population, with the same statuses, padding and chunk order as
one process.  ``chunk_size`` is rounded up to a multiple of the devices per process (the
least common multiple where processes hold different numbers); choose it so that there
are at least as many chunks as processes.

The processes agree on the chunks through JAX's distributed key-value store, which also
carries failures: an exception in one process (an unreadable checkpoint, a mismatched
population) is raised in the others as a `PeerError` (a ``RuntimeError``) naming that
process and its exception, and a process that exits before the gather (``sys.exit``, an
uncaught exception, the end of its script) is reported by the others within a fraction of
a second.  A process that dies without exiting (``SIGKILL``, a lost host) stops sending
heartbeats; JAX's coordination service then stops the others ("Terminating process
because the JAX distributed service detected fatal errors ... another task died") after
``heartbeat_timeout_seconds`` (`initialize`; JAX's default 100 s), never a hang.  A process
that is alive but never reaches the call (a different program) is not detected.

Resumable runs: ``checkpoint=directory`` writes every finished chunk to
``directory/chunk_00000.npz`` … (atomically; with several processes each process writes
the chunks it evaluates, and every process the same manifest) beside a manifest that
fingerprints the run: population size, chunk size and a SHA-256 over ``fn``, ``shared``
and ``members`` -- their tree structure, static fields and options by value, arrays by
dtype, shape and content, and callables (``fn``, ``where=``, objectives) by qualified
name, code (byte code, constants, names) and closure values -- plus the optional
``run_id`` (name a run whose callables the code hash cannot tell apart, e.g. callable
objects with hidden state).  Each chunk file also stores the run fingerprint and its
chunk index.  Calling again with the same arguments loads the finished chunks and
evaluates only the missing ones, so a study interrupted after hours resumes where it
stopped -- with the same number of processes or another (the fingerprint does not depend
on the process count; a chunk that one process finds is not evaluated again, and with a
directory that not every host sees, the lowest-numbered process that holds it sends it to
the others).  Refused with a ``ValueError`` naming the path: a directory that holds a
different run, chunk files without ``manifest.json``, a chunk of another run or with
another index, and an unreadable (truncated, corrupt) chunk file -- delete that file
to recompute its chunk, or the directory to start over.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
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

__all__ = ["population_map", "leading_size", "initialize", "layout", "plan_chunks", "PeerError"]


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
    """``tree``'s arrays placed on ``mesh`` (devices of this process only) by ``spec``."""
    sharding = NamedSharding(mesh, spec)
    dyn, st = eqx.partition(tree, eqx.is_array)
    return eqx.combine(jax.tree.map(lambda x: jax.device_put(x, sharding), dyn), st)


def _to_host(tree):
    dyn, st = eqx.partition(tree, eqx.is_array)
    return eqx.combine(jax.tree.map(np.asarray, dyn), st)


def _evaluate(fn, shared, part, devices):
    """``fn`` over one (padded) chunk on ``devices`` (all of this process), as NumPy."""
    if len(devices) == 1:
        return _to_host(_run_vmap(fn, shared, jax.device_put(part, devices[0])))
    mesh, run = _runner_for(devices)
    return _to_host(run(fn, _to_global(shared, mesh, P()), _to_global(part, mesh, P("batch"))))


def _template(fn, shared, part):
    """(tree structure, static parts, leaf shapes/dtypes) of ``fn``'s output on one chunk,
    by tracing only."""
    shape = eqx.filter_eval_shape(lambda m: jax.vmap(lambda x: fn(shared, x))(m), part)
    is_leaf = lambda x: isinstance(x, jax.ShapeDtypeStruct)  # noqa: E731
    dyn_t, st_t = eqx.partition(shape, is_leaf)
    return jax.tree.structure(dyn_t), st_t, jax.tree.leaves(dyn_t)


def _devices_by_process(devices) -> dict[int, list]:
    """The members of ``devices`` grouped by the process that holds them (sorted)."""
    out: dict[int, list] = {}
    for d in devices:
        out.setdefault(int(d.process_index), []).append(d)
    return dict(sorted(out.items()))


def plan_chunks(n_chunks: int, have: dict[int, set], workers: Sequence[int]) -> tuple[set, dict[int, int]]:
    """Which process provides which chunk of a multi-process run.

    ``have[p]`` is the set of chunks process ``p`` found in its checkpoint (every process
    of the run is a key), ``workers`` the processes that hold devices of the run.
    Returns ``(everywhere, source)``: the chunks every process holds already (each loads
    its own copy), and for every other chunk the process that sends it to the others --
    the lowest-numbered process holding it, else (a chunk nobody holds) the worker that
    evaluates it, round robin over the missing chunks in order.
    """
    everywhere = set.intersection(*(set(v) for v in have.values())) if have else set()
    source: dict[int, int] = {}
    missing = []
    for k in range(n_chunks):
        if k in everywhere:
            continue
        holders = [p for p, ks in have.items() if k in ks]
        if holders:
            source[k] = min(holders)
        else:
            missing.append(k)
    for j, k in enumerate(missing):
        source[k] = int(workers[j % len(workers)])
    return everywhere, source


class PeerError(RuntimeError):
    """Another process of a multi-process `population_map` failed, exited or was lost."""


_CALLS = itertools.count()
_EXITED = "jaxrail/exited/"


def _distributed_state():
    from jax._src import distributed
    return distributed.global_state


@atexit.register
def _mark_exit():     # registered after jax's own atexit hook, so it runs before jax.distributed.shutdown
    """Tell the other processes that this one is leaving (they raise `PeerError` instead
    of waiting for it)."""
    try:
        gs = _distributed_state()
        if gs.client is not None and gs.num_processes > 1:
            gs.client.key_value_set(f"{_EXITED}{gs.process_id}", "exited")
    except Exception:  # noqa: BLE001 -- best effort while the interpreter exits
        pass


class _Rendezvous:
    """Agreement points of one multi-process `population_map` call, through JAX's
    distributed key-value store (every process makes the same calls in the same order,
    so the call counter names the same call everywhere)."""

    def __init__(self, label: str):
        gs = _distributed_state()
        self.client = gs.client
        self.label = label
        self.me, self.n = jax.process_index(), jax.process_count()
        if self.client is None:
            raise RuntimeError(f"{label}: {self.n} processes but no jax.distributed client; call "
                               f"jaxrail.parallel.initialize() (or jax.distributed.initialize()) first")
        self.prefix = f"jaxrail/population_map/{next(_CALLS)}"

    def _dir(self, key: str) -> dict[int, str]:
        try:
            items = self.client.key_value_dir_get(key)
        except Exception as e:  # noqa: BLE001 -- the coordination service is gone
            raise PeerError(f"{self.label}: process {self.me} lost the JAX coordination service (hosted by "
                            f"process 0), which most likely died: {e}") from None
        return {int(k.rstrip("/").rsplit("/", 1)[1]): v for k, v in items}

    def exchange(self, stage: str, value: str) -> dict[int, str]:
        """Publish ``value`` for ``stage`` and wait until every process has; raises
        `PeerError` as soon as another process reports an error or has exited."""
        self.client.key_value_set(f"{self.prefix}/{stage}/{self.me}", value)
        delay = 1e-3
        while True:
            got = self._dir(f"{self.prefix}/{stage}/")
            if len(got) == self.n:       # complete: a peer's later error is met at a later point
                return got
            # The exit marks are read *before* the errors: a process publishes its error
            # before it exits, so a peer seen as exited here has its error (if any) visible
            # in the read below.  In the other order a starved poller could miss the error,
            # then see the exit, and report "exited" for a peer that failed.
            exited = self._dir(_EXITED)
            errors = {p: m for p, m in self._dir(f"{self.prefix}/error/").items() if p != self.me}
            if errors:
                p, msg = min(errors.items())
                raise PeerError(f"{self.label}: process {p} of {self.n} failed: {msg}")
            gone = sorted(p for p in exited if p not in got)
            if gone:
                raise PeerError(f"{self.label}: process(es) {gone} of {self.n} exited before reaching this "
                                f"population_map call's {stage!r} point (see their logs); process {self.me} "
                                f"stops instead of waiting")
            time.sleep(delay)
            delay = min(2 * delay, 0.05)

    @contextlib.contextmanager
    def reporting(self):
        """Publish an exception raised in this process so that the others raise too."""
        try:
            yield
        except PeerError:
            raise
        except BaseException as e:
            with contextlib.suppress(Exception):
                self.client.key_value_set(f"{self.prefix}/error/{self.me}", f"{type(e).__name__}: {e}"[:4000])
            raise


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
        else:      # every process writes the same manifest (atomically), so no process waits for another
            self.dir.mkdir(parents=True, exist_ok=True)
            self._atomic(path, lambda f: f.write(json.dumps(manifest, indent=1).encode()))

    def _path(self, k: int) -> Path:
        return self.dir / f"chunk_{k:05d}.npz"

    def _atomic(self, path: Path, write):
        tmp = path.with_name(f"{path.name}.{jax.process_index()}-{os.getpid()}.tmp")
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
        chunk_size: members per chunk (default: all of them; with several processes an
            equal share per process); rounded up to a multiple of the devices per process
            (a chunk runs on the devices of one process).  A population smaller than ``chunk_size`` runs as one chunk
            of its own size (a new shape compiles again) unless ``pad_to_chunk``.
        devices: devices to shard over (default ``jax.devices()``: every device of every
            process).
        progress: print one line per chunk to stderr (members done, elapsed, rate); with
            several processes each process prints the chunks it loads or evaluates.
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
        ``fn``'s output with a leading axis B, as NumPy arrays on the host (in every
        process).

    Raises:
        PeerError: with several processes, when another process failed in this call (its
            exception is named), exited before it or was lost (see the module docstring).
    """
    n = leading_size(members)
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError(f"{label}: devices is empty")
    by_process = _devices_by_process(devices)
    per_process = math.lcm(*(len(v) for v in by_process.values()))
    chunk = (n if len(by_process) == 1 or jax.process_count() == 1 else -(-n // len(by_process))) \
        if chunk_size is None else int(chunk_size)
    if chunk < 1:
        raise ValueError(f"{label}: chunk_size must be >= 1, got {chunk_size}")
    chunk = -(-(chunk if pad_to_chunk else min(chunk, n)) // per_process) * per_process
    n_chunks = -(-n // chunk)
    rv = _Rendezvous(label) if jax.process_count() > 1 else None
    ck = None
    if checkpoint is not None:
        with rv.reporting() if rv is not None else contextlib.nullcontext():   # a bad directory: every process raises
            ck = _Checkpoint(checkpoint, {"version": 2, "members": n, "chunk_size": chunk, "chunks": n_chunks,
                                          "run_id": run_id,
                                          "fingerprint": _fingerprint(fn, shared, members, run_id)}, label)
    run = dict(fn=fn, shared=shared, members=members, n=n, chunk=chunk, n_chunks=n_chunks, ck=ck,
               progress=progress, label=label, unit=unit, checkpoint=checkpoint)
    if rv is not None:
        results = _map_processes(rv, by_process, **run)
    else:
        results = _map_one_process(devices, **run)
    if len(results) == 1:
        return results[0]
    return jax.tree.map(lambda *xs: np.concatenate(xs, axis=0), *results)


def _bounds(k: int, chunk: int, n: int) -> tuple[int, int]:
    return k * chunk, min((k + 1) * chunk, n)


def _map_one_process(devices, *, fn, shared, members, n, chunk, n_chunks, ck, progress, label, unit,
                     checkpoint) -> list:
    """The chunks of a single-process run, in order (loaded or evaluated)."""
    template = None
    results = []
    t_start = time.perf_counter()
    for k in range(n_chunks):
        lo, hi = _bounds(k, chunk, n)
        part = _slice(members, lo, hi, chunk)
        stored = None if ck is None else ck.load(k)
        if stored is not None:
            if template is None:       # the output's structure (static parts included), by tracing only
                template = _template(fn, shared, part)
            results.append(eqx.combine(jax.tree.unflatten(template[0], stored), template[1]))
            if progress:
                print(f"{label}: chunk {k + 1}/{n_chunks} loaded from {str(checkpoint)!r}", file=sys.stderr,
                      flush=True)
            continue
        out = _evaluate(fn, shared, part, devices)
        results.append(jax.tree.map(lambda x, m=hi - lo: x[:m], out))
        if ck is not None:
            ck.save(k, results[-1])
        if progress:
            el = time.perf_counter() - t_start
            print(f"{label}: chunk {k + 1}/{n_chunks}, {hi}/{n} members, {el:.1f} s, "
                  f"{hi * unit[1] / el:.1f} {unit[0]}/s", file=sys.stderr, flush=True)
    return results


def _map_processes(rv, by_process, *, fn, shared, members, n, chunk, n_chunks, ck, progress, label, unit,
                   checkpoint) -> list:
    """The chunks of a multi-process run, in order: agree on the finished chunks, evaluate
    this process's share on its own devices, then exchange what not every process holds
    (see the module docstring)."""
    from jax.experimental import multihost_utils

    me, n_proc = jax.process_index(), jax.process_count()
    mine = by_process.get(me, [])
    with rv.reporting():
        stored: dict[int, list] = {}
        if ck is not None:
            for k in range(n_chunks):
                leaves = ck.load(k)
                if leaves is not None:
                    stored[k] = leaves
        device_ids = {str(p): [int(d.id) for d in ds] for p, ds in by_process.items()}
        info = json.dumps({"members": n, "chunk_size": chunk, "chunks": n_chunks, "devices": device_ids,
                           "have": sorted(stored)})
        infos = {p: json.loads(v) for p, v in rv.exchange("start", info).items()}
        shapes = {p: (v["members"], v["chunk_size"], v["chunks"]) for p, v in infos.items()}
        if len(set(shapes.values())) != 1:
            raise ValueError(f"{label}: the processes disagree on the population (members, chunk_size, chunks) "
                             f"= {shapes}; every process must call it with the same inputs")
        if any(v["devices"] != device_ids for v in infos.values()):
            raise ValueError(f"{label}: the processes were given different devices "
                             f"({ {p: v['devices'] for p, v in infos.items()} }); give every process the same "
                             f"global list (the default jax.devices()), not its jax.local_devices()")
        everywhere, source = plan_chunks(n_chunks, {p: set(v["have"]) for p, v in infos.items()},
                                         list(by_process))
        template = _template(fn, shared, _slice(members, 0, min(chunk, n), chunk))
        local: dict[int, list] = {k: v for k, v in stored.items()}     # trimmed leaves per chunk
        full: dict[int, list] = {}                                     # chunk-length leaves this process sends
        t_start, done = time.perf_counter(), 0
        for k in range(n_chunks):
            lo, hi = _bounds(k, chunk, n)
            if k in stored:
                if progress:
                    print(f"{label} [process {me}/{n_proc}]: chunk {k + 1}/{n_chunks} loaded from "
                          f"{str(checkpoint)!r}", file=sys.stderr, flush=True)
                continue
            if source.get(k) != me:
                continue
            out = _evaluate(fn, shared, _slice(members, lo, hi, chunk), mine)
            leaves = jax.tree.leaves(eqx.filter(out, eqx.is_array))
            full[k] = leaves
            local[k] = [x[:hi - lo] for x in leaves]
            if ck is not None:
                ck.save(k, jax.tree.map(lambda x, m=hi - lo: x[:m], out))
            done += hi - lo
            if progress:
                el = time.perf_counter() - t_start
                print(f"{label} [process {me}/{n_proc}]: chunk {k + 1}/{n_chunks} evaluated, {done} members "
                      f"here, {el:.1f} s, {done * unit[1] / el:.1f} {unit[0]}/s", file=sys.stderr, flush=True)
        rv.exchange("done", "ok")
    sends = {p: sorted(k for k, q in source.items() if q == p) for p in range(n_proc)}
    slots = max(len(v) for v in sends.values())
    if slots:
        mine_out = []
        for i, sd in enumerate(template[2]):
            buf = np.zeros((slots,) + tuple(sd.shape), dtype=sd.dtype)
            for j, k in enumerate(sends[me]):
                x = full[k][i] if k in full else local[k][i]
                buf[j, :x.shape[0]] = x
            mine_out.append(buf)
        try:
            gathered = multihost_utils.process_allgather(mine_out, tiled=False)
        except Exception as e:  # noqa: BLE001 -- a peer died inside the collective
            raise PeerError(f"{label}: gathering the population across {n_proc} processes failed in process "
                            f"{me} ({type(e).__name__}: {e}); another process has most likely died, see its "
                            f"log") from None
        for p, ks in sends.items():
            for j, k in enumerate(ks):
                if k not in local:
                    lo, hi = _bounds(k, chunk, n)
                    local[k] = [np.asarray(g[p, j, :hi - lo]) for g in gathered]
    return [eqx.combine(jax.tree.unflatten(template[0], local[k]), template[1]) for k in range(n_chunks)]


_SLURM = ("SLURM_JOB_ID", "SLURM_STEP_NODELIST", "SLURM_NTASKS", "SLURM_PROCID", "SLURM_LOCALID")
_OMPI = ("OMPI_MCA_orte_hnp_uri", "OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK")


def _env_int(name: str, lo: int) -> int | None:
    """Environment variable ``name`` as an integer >= ``lo`` (None when unset; ValueError
    naming it otherwise)."""
    v = os.environ.get(name)
    if v is None or v.strip() == "":
        return None
    try:
        i = int(v)
    except ValueError:
        raise ValueError(f"environment variable {name} must be an integer >= {lo}, got {v!r}") from None
    if i < lo:
        raise ValueError(f"environment variable {name} must be an integer >= {lo}, got {v!r}")
    return i


def _resolve_count(value, arg_name: str, env_name: str, lo: int, cluster: str | None,
                   cluster_names: dict[str, str]) -> tuple[int | None, str]:
    """(value, the name it came from): the argument if given (an integer >= ``lo``), else the
    JAX_ environment variable, else the cluster's variable; None when none is set."""
    if value is not None:
        if not isinstance(value, int) or isinstance(value, bool) or value < lo:
            raise ValueError(f"{arg_name} must be an integer >= {lo}, got {value!r}")
        return value, arg_name
    value = _env_int(env_name, lo)
    if value is None and cluster is not None:
        env_name = cluster_names[cluster]
        value = _env_int(env_name, lo)
    return value, env_name


def _check_address(address: str, name: str) -> str:
    """``host:port`` with a port in 1..65535 (ValueError naming ``name`` otherwise)."""
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{name} must be 'host:port' with a port in 1..65535, got {address!r}")
    return address


def layout() -> str:
    """One line: this process's index and the process count, its devices and the global
    device count, e.g. ``jaxrail: process 0/2 on host-a, 1 cpu device(s) here (ids [0]),
    2 in all``.  Starts JAX's backend if it has not started."""
    here = jax.local_devices()
    return (f"jaxrail: process {jax.process_index()}/{jax.process_count()} on {os.uname().nodename}, "
            f"{len(here)} {here[0].platform} device(s) here (ids {[d.id for d in here]}), "
            f"{len(jax.devices())} in all")


def initialize(coordinator_address: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, *, local_device_ids=None, initialization_timeout: int = 300,
               heartbeat_timeout_seconds: int = 100, shutdown_timeout_seconds: int = 300,
               quiet: bool = False) -> str:
    """Join the processes of a multi-process run (`jax.distributed.initialize`), or do
    nothing when this process is alone; returns (and prints to stderr unless ``quiet``)
    the one-line `layout`.

    Call it first, before any JAX computation, in every process of the same program.
    Each argument left ``None`` is read from the environment:

    * ``coordinator_address`` (``host:port`` of process 0): ``JAX_COORDINATOR_ADDRESS``
      (read by JAX itself too); under SLURM or Open MPI JAX derives it from the job.
    * ``num_processes``: ``JAX_NUM_PROCESSES``, else ``SLURM_NTASKS`` / ``OMPI_COMM_WORLD_SIZE``.
    * ``process_id``: ``JAX_PROCESS_ID``, else ``SLURM_PROCID`` / ``OMPI_COMM_WORLD_RANK``.

    Alone means: one process (``num_processes == 1``), or no coordinator address, process
    count or SLURM/Open MPI job in sight; then nothing is initialised.  Calling it again
    after the processes are joined only returns the layout.  On CPU the cross-process
    collectives are gloo's (``jax_cpu_collectives_implementation``, set unless the caller
    set another).  ``heartbeat_timeout_seconds`` bounds how long the others run on after a
    process dies without exiting (JAX's coordination service then stops them with an
    error); ``initialization_timeout`` how long to wait for all processes to join;
    ``shutdown_timeout_seconds`` how long an exiting process waits for the others.

    Raises:
        ValueError: naming the argument or environment variable that is malformed (not
            an integer, an address without a port, a process id outside 0..N-1), or
            the one that is missing (a coordinator address without a process count, or
            the other way round).
    """
    gs = _distributed_state()
    if gs.client is not None:
        return _report(quiet)
    cluster = "slurm" if all(v in os.environ for v in _SLURM) else (
        "ompi" if all(v in os.environ for v in _OMPI) else None)
    if coordinator_address is not None:
        address, address_name = str(coordinator_address), "coordinator_address"
    else:
        address, address_name = os.environ.get("JAX_COORDINATOR_ADDRESS") or None, "JAX_COORDINATOR_ADDRESS"
    if address is not None:
        _check_address(address, address_name)
    num_processes, n_name = _resolve_count(num_processes, "num_processes", "JAX_NUM_PROCESSES", 1, cluster,
                                           {"slurm": "SLURM_NTASKS", "ompi": "OMPI_COMM_WORLD_SIZE"})
    process_id, id_name = _resolve_count(process_id, "process_id", "JAX_PROCESS_ID", 0, cluster,
                                         {"slurm": "SLURM_PROCID", "ompi": "OMPI_COMM_WORLD_RANK"})
    if num_processes is None and address is None:
        return _report(quiet)                       # alone
    if num_processes == 1:
        return _report(quiet)
    if num_processes is None:
        raise ValueError(f"{address_name} is set ({address!r}) but the number of processes is not: set "
                         f"JAX_NUM_PROCESSES (or pass num_processes=)")
    if address is None and cluster is None:
        raise ValueError(f"{n_name} = {num_processes} but no coordinator address: set JAX_COORDINATOR_ADDRESS "
                         f"to process 0's host:port (or pass coordinator_address=)")
    if process_id is None:
        raise ValueError(f"{num_processes} processes but no process id: set JAX_PROCESS_ID to 0..{num_processes - 1} "
                         f"(or pass process_id=)")
    if process_id >= num_processes:
        raise ValueError(f"{id_name} = {process_id} must be below the number of processes ({n_name} = "
                         f"{num_processes})")
    if jax.config.jax_cpu_collectives_implementation in (None, "", "none"):
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(address, num_processes, process_id, local_device_ids=local_device_ids,
                                   initialization_timeout=int(initialization_timeout),
                                   heartbeat_timeout_seconds=int(heartbeat_timeout_seconds),
                                   shutdown_timeout_seconds=int(shutdown_timeout_seconds))
    except RuntimeError as e:
        raise RuntimeError(f"jaxrail.parallel.initialize: {e} (call it before any JAX computation)") from e
    return _report(quiet)


def _report(quiet: bool) -> str:
    line = layout()
    if not quiet:
        print(line, file=sys.stderr, flush=True)
    return line
